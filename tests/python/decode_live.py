#!/usr/bin/env python3
"""A client nobody on the project wrote: decodes a gateway's live output with PyPI's
`eclipse-zenoh` and `cbor2` only, following protocol/README.md.

It listens as a zenoh peer on --listen (the gateway is started with that endpoint among its
--connect ones), prints `{"ready": true}` once listening, then for --seconds collects the
device's trace frames and events, queries its `state`, checks every message against the
documented format, and prints one JSON line per frame ({"frame": {...}}) and a final
{"summary": {...}}. Exit status 1 when any check failed (the failures are in the summary).
"""

import argparse
import json
import math
import sys
import time
import uuid

import cbor2
import zenoh

COLUMNS = ["angle_deg", "velocity_dps", "torque_desired_nm", "torque_user_nm", "torque_estimated_nm"]
EVENT_KINDS = {
    "trial_started", "trial_ended", "clonus_triggered", "clonus_beat", "clonus_sustained",
    "valid_tap", "invalid_tap", "catch", "fault", "fault_cleared", "e_stop",
}


def as_uuid(value):
    """uuid per the README: 36-character text (bytes accepted too), or null."""
    if value is None:
        return None
    if isinstance(value, (bytes, bytearray)):
        return str(uuid.UUID(bytes=bytes(value)))
    return str(uuid.UUID(value))


def unseal(msg):
    """Events and state replies come in a `Sealed` envelope (protocol/README.md): the message is
    the CBOR in its `body`. (Checking the Ed25519 signature needs the enrolled key; this client
    only reads.)"""
    if isinstance(msg, dict) and {"signer", "body", "sig", "nonce"} <= msg.keys():
        if len(msg["sig"]) != 64:
            raise ValueError("a seal's signature is 64 bytes")
        return cbor2.loads(msg["body"])
    return msg


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--listen", required=True)
    ap.add_argument("--site", required=True)
    ap.add_argument("--device", required=True)
    ap.add_argument("--seconds", type=float, default=3.0)
    args = ap.parse_args()

    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", json.dumps([args.listen]))
    session = zenoh.open(conf)
    base = f"nmt/v1/{args.site}/{args.device}"
    traces = session.declare_subscriber(f"{base}/trace")
    events = session.declare_subscriber(f"{base}/event")
    print(json.dumps({"ready": True}), flush=True)

    failures = []
    frames = []
    kinds = []
    # Wait for the gateway to connect and publish (up to 30 s), then collect for --seconds.
    deadline = time.monotonic() + 30.0
    collect_until = None
    while time.monotonic() < (collect_until or deadline):
        sample = traces.try_recv()
        if sample is None:
            ev = events.try_recv()
            if ev is not None:
                e = unseal(cbor2.loads(ev.payload.to_bytes()))
                if e.get("v") != 1 or e.get("kind") not in EVENT_KINDS or not isinstance(e.get("tick"), int):
                    failures.append(f"bad event {e!r}")
                kinds.append(e.get("kind"))
            else:
                time.sleep(0.002)
            continue
        f = cbor2.loads(sample.payload.to_bytes())
        if collect_until is None:
            collect_until = time.monotonic() + args.seconds
        if f.get("v") != 1:
            failures.append(f"frame with v={f.get('v')!r}")
        if f.get("device") != args.device:
            failures.append(f"frame for device {f.get('device')!r}")
        n = len(f.get("angle_deg", []))
        if not 1 <= n <= 20:
            failures.append(f"frame with {n} samples")
        for c in COLUMNS:
            col = f.get(c)
            if not isinstance(col, list) or len(col) != n:
                failures.append(f"column {c} has the wrong length")
            elif not all(isinstance(x, float) and math.isfinite(x) for x in col):
                failures.append(f"column {c} has a non-finite or non-float value")
        if not isinstance(f.get("first_tick"), int):
            failures.append("first_tick is not an unsigned integer")
        t0 = f.get("first_tick_unix_ns")
        if t0 is not None and abs(t0 / 1e9 - time.time()) > 60:
            failures.append(f"first_tick_unix_ns {t0} is not near now")
        frames.append({
            "first_tick": f["first_tick"],
            "trial_id": as_uuid(f.get("trial_id")),
            **{c: f[c] for c in COLUMNS},
        })
    if not frames:
        failures.append("no trace frame arrived within 30 s")

    # Frames of one device are contiguous: each starts where the previous ended.
    gaps = 0
    for a, b in zip(frames, frames[1:]):
        if b["first_tick"] != a["first_tick"] + len(a["angle_deg"]):
            gaps += 1
    if gaps:
        failures.append(f"{gaps} discontinuities between consecutive frames")

    state = None
    for reply in session.get(f"{base}/state", timeout=5.0):
        if reply.ok is not None:
            state = unseal(cbor2.loads(reply.ok.payload.to_bytes()))
    if state is None:
        failures.append("no reply to the state query")
    else:
        for field, kind in [("v", int), ("site", str), ("device", str), ("trainer", str),
                            ("condition", str), ("parameter_set", str), ("estopped", bool), ("tick", int)]:
            if not isinstance(state.get(field), kind):
                failures.append(f"state.{field} is {state.get(field)!r}")
        if state.get("device") != args.device or state.get("site") != args.site:
            failures.append(f"state names {state.get('site')}/{state.get('device')}")

    for fr in frames:
        print(json.dumps({"frame": fr}))
    summary = {
        "frames": len(frames),
        "samples": sum(len(fr["angle_deg"]) for fr in frames),
        "event_kinds": sorted(set(k for k in kinds if k)),
        "state": {k: (v if not isinstance(v, (bytes, bytearray)) else as_uuid(v)) for k, v in (state or {}).items()},
        "failures": failures,
    }
    print(json.dumps({"summary": summary}), flush=True)
    session.close()
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
