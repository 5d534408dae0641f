#!/usr/bin/env python3
"""Validates a JSON array of xAPI statements against xAPI 1.0.3 statement rules.

    python3 tests/reference/validate_xapi.py statements.json

Two independent checks, both must pass:
1. JSON Schema (Draft 7) written from the 1.0.3 specification
   (tests/reference/xapi_statement_1_0_3.schema.json) plus the rules a schema cannot say:
   score.min < score.max, min <= raw <= max, the timestamp parses, verb ids are ADL verbs.
2. ADL's TinCanPython (`pip install tincan`) parses actor, verb, object, result and
   timestamp of every statement into its typed model (it raises on wrong types, empty
   account names, bad ISO 8601 durations). Its UUID check predates RFC 9562 and rejects
   UUIDv7, which our session ids (context.registration) are, so `context` is checked by
   the schema only.
Exits 1 with the first errors, 0 when every statement is valid. Needs `jsonschema` and
`tincan` (the Rust test installs both into a venv under the cargo target directory).
"""
import datetime
import json
import pathlib
import sys

import jsonschema
import tincan

SCHEMA = json.loads(pathlib.Path(__file__).with_name("xapi_statement_1_0_3.schema.json").read_text())
ADL = "http://adlnet.gov/expapi/verbs/"


def extra_rules(s):
    errors = []
    score = (s.get("result") or {}).get("score")
    if score:
        lo, hi, raw = score.get("min"), score.get("max"), score.get("raw")
        if lo is not None and hi is not None and not lo < hi:
            errors.append("score.min must be less than score.max")
        if raw is not None and lo is not None and raw < lo:
            errors.append("score.raw below score.min")
        if raw is not None and hi is not None and raw > hi:
            errors.append("score.raw above score.max")
    try:
        datetime.datetime.fromisoformat(s["timestamp"].replace("Z", "+00:00"))
    except (KeyError, ValueError) as e:
        errors.append(f"timestamp: {e}")
    if not s["verb"]["id"].startswith(ADL):
        errors.append(f"verb {s['verb']['id']} is not an ADL verb")
    return errors


def main(path):
    statements = json.loads(pathlib.Path(path).read_text())
    if not isinstance(statements, list) or not statements:
        print("expected a non-empty JSON array of statements")
        return 1
    validator = jsonschema.Draft7Validator(SCHEMA)
    failures = 0
    for i, s in enumerate(statements):
        errors = [f"{'/'.join(map(str, e.absolute_path)) or '(statement)'}: {e.message}" for e in validator.iter_errors(s)]
        if not errors:
            errors += extra_rules(s)
            try:
                typed = {k: v for k, v in s.items() if k != "context"}
                tincan.Statement(typed)
            except Exception as e:  # tincan raises TypeError, ValueError and its own errors
                errors.append(f"tincan: {type(e).__name__}: {e}")
        if errors:
            failures += 1
            if failures <= 5:
                print(f"statement {i}: " + "; ".join(errors))
    print(f"{len(statements)} statements, {failures} invalid")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
