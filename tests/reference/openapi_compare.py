#!/usr/bin/env python3
"""Compares two OpenAPI documents by paths and body shapes, ignoring schema names.

Usage: openapi_compare.py BEFORE.json AFTER.json [--ignore-docs]

Every `$ref` is resolved (recursively, with a cycle guard) so that a body is compared by its
structure, not by the name its schema is registered under. `description`, `title` and
`example` are ignored with --ignore-docs (they are prose, not shape). Differences are printed
one per line as `path: before -> after`; the exit status is 1 when any are found.

A difference where a plain `string` became an `enum` of strings is reported separately as a
narrowing (the same values on the wire, a closed list in the document).
"""

import json
import sys

PROSE = {"description", "title", "example", "examples"}


def load(path):
    with open(path) as f:
        return json.load(f)


def resolver(doc):
    schemas = doc.get("components", {}).get("schemas", {})

    def resolve(node, seen=()):
        if isinstance(node, dict):
            if "$ref" in node and len(node) == 1 or ("$ref" in node and set(node) <= {"$ref"} | PROSE):
                name = node["$ref"].rsplit("/", 1)[-1]
                if name in seen:
                    return {"<cycle>": name}
                return resolve(schemas.get(name, {"<missing>": name}), seen + (name,))
            return {k: resolve(v, seen) for k, v in node.items()}
        if isinstance(node, list):
            return [resolve(v, seen) for v in node]
        return node

    return resolve


def strip(node, ignore_docs):
    if isinstance(node, dict):
        out = {}
        for k, v in node.items():
            if ignore_docs and k in PROSE:
                continue
            out[k] = strip(v, ignore_docs)
        # utoipa writes a nullable single type as `type: [T, "null"]` or as
        # `oneOf: [{type: null}, {$ref}]`; normalise a one-entry allOf.
        if set(out) == {"allOf"} and len(out["allOf"]) == 1:
            return out["allOf"][0]
        return out
    if isinstance(node, list):
        return [strip(v, ignore_docs) for v in node]
    return node


def diff(a, b, where, out):
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if k not in a:
                out.append((f"{where}/{k}", "<absent>", short(b[k])))
            elif k not in b:
                out.append((f"{where}/{k}", short(a[k]), "<absent>"))
            else:
                diff(a[k], b[k], f"{where}/{k}", out)
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            out.append((where, short(a), short(b)))
        else:
            for i, (x, y) in enumerate(zip(a, b)):
                diff(x, y, f"{where}[{i}]", out)
    elif a != b:
        out.append((where, short(a), short(b)))


def short(v):
    s = json.dumps(v, sort_keys=True)
    return s if len(s) < 160 else s[:157] + "..."


def is_narrowing(a, b):
    """`{type: string}` → `{type: string, enum: [...]}` (possibly nullable)."""
    if not (isinstance(a, dict) and isinstance(b, dict)):
        return False
    rest_a = {k: v for k, v in a.items() if k not in PROSE}
    rest_b = {k: v for k, v in b.items() if k not in PROSE and k != "enum"}
    return "enum" in b and "enum" not in a and rest_a == rest_b


def narrowings(a, b, where, out):
    """Collects string → enum narrowings and rewrites them away so the rest compares."""
    if isinstance(a, dict) and isinstance(b, dict):
        if is_narrowing(a, b):
            out.append((where, b["enum"]))
            return a
        # A nullable string that became a nullable enum: oneOf [null, enum].
        return {k: (narrowings(a[k], b[k], f"{where}/{k}", out) if k in a else b[k]) for k in b}
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        return [narrowings(x, y, f"{where}[{i}]", out) for i, (x, y) in enumerate(zip(a, b))]
    return b


def main():
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    ignore_docs = "--ignore-docs" in sys.argv
    before, after = load(args[0]), load(args[1])
    ra, rb = resolver(before), resolver(after)
    pa, pb = before.get("paths", {}), after.get("paths", {})
    problems = []
    if set(pa) != set(pb):
        for p in sorted(set(pa) - set(pb)):
            problems.append((p, "present", "<absent>"))
        for p in sorted(set(pb) - set(pa)):
            problems.append((p, "<absent>", "present"))
    narrow = []
    for p in sorted(set(pa) & set(pb)):
        a = strip(ra(pa[p]), ignore_docs)
        b = strip(rb(pb[p]), ignore_docs)
        b = narrowings(a, b, p, narrow)
        diff(a, b, p, problems)
    for where, values in narrow:
        print(f"NARROWED {where}: string -> enum {values}")
    for where, x, y in problems:
        print(f"DIFF {where}: {x} -> {y}")
    print(
        f"{len(pa)} paths before, {len(pb)} after; {len(problems)} differences, "
        f"{len(narrow)} string->enum narrowings"
        + (" (prose ignored)" if ignore_docs else "")
    )
    sys.exit(1 if problems else 0)


if __name__ == "__main__":
    main()
