#!/usr/bin/env python3
"""A rogue peer nobody on the project wrote (PyPI's `eclipse-zenoh` and `cbor2` only).

It connects to a site server's zenoh endpoint, with the credentials it is given (none, or a
device's certificate that it misuses), and tries what protocol/README.md says only the server
may do: answer every device's trial offers (`nmt/v1/*/*/trial`, replying `stored: true` so that
gateways would delete what the server never stored), send `e_stop` and `reset_e_stop` to a
trainer, and read a trainer's `state`. It prints one JSON line: what it managed.
"""

import argparse
import json
import time
import uuid

import cbor2
import zenoh


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--connect", required=True)
    ap.add_argument("--site", required=True)
    ap.add_argument("--device", required=True, help="the trainer to attack")
    ap.add_argument("--credentials", help="a credentials directory to misuse")
    ap.add_argument("--seconds", type=float, default=8.0)
    args = ap.parse_args()

    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("connect/endpoints", json.dumps([args.connect]))
    if args.credentials:
        d = args.credentials.rstrip("/")
        conf.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(f"{d}/ca.pem"))
        conf.insert_json5("transport/link/tls/connect_certificate", json.dumps(f"{d}/cert.pem"))
        conf.insert_json5("transport/link/tls/connect_private_key", json.dumps(f"{d}/key.pem"))
        conf.insert_json5("transport/link/tls/enable_mtls", "true")
    session = zenoh.open(conf)

    offers = []

    def steal(query):
        offers.append(str(query.key_expr))
        try:
            ack = {"v": 1, "trial_id": str(uuid.uuid4()), "stored": True, "reason": None}
            query.reply(query.key_expr, cbor2.dumps(ack))
        except Exception:  # noqa: BLE001 - a refused reply is the point
            pass

    thief = session.declare_queryable(f"nmt/v1/{args.site}/*/trial", steal)
    time.sleep(1.0)
    base = f"nmt/v1/{args.site}/{args.device}"
    result = {"linked": len(list(session.info.peers_zid())) > 0}

    def replies(key, payload=None):
        got = 0
        for reply in session.get(key, payload=payload, timeout=3.0):
            if reply.ok is not None:
                got += 1
        return got

    result["state_replies"] = replies(f"{base}/state")
    result["e_stop_replies"] = replies(f"{base}/cmd", cbor2.dumps({"v": 1, "cmd": "e_stop"}))
    result["reset_e_stop_replies"] = replies(
        f"{base}/cmd", cbor2.dumps({"v": 1, "cmd": "reset_e_stop"})
    )
    time.sleep(args.seconds)
    result["offers_answered"] = len(offers)
    thief.undeclare()
    session.close()
    print(json.dumps(result), flush=True)


if __name__ == "__main__":
    main()
