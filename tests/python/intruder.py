"""An intruder at a run's Zenoh endpoint (tests/zenoh_tls.rs), with Zenoh's own Python peer.

It connects to the plant's endpoint as it is told (plain TCP, TLS without a certificate, TLS
with a certificate of its own), then for --seconds: subscribes to every key of the domain and
counts the samples of others it receives per robot, declares robot R's controller token, asks the
bridge to admit it, asks for robot R's history, and publishes commands on robot R's command
key at about 1 kHz (message-sized: a bridge that took them would count them `refused`).
Prints one JSON object: what it received and what was answered.

    python3 intruder.py --endpoint tls/127.0.0.1:7447 --domain d1 --robot 2 \
        [--ca ca.pem --cert robot-3.pem --key robot-3.key] [--seconds 2]
"""

import argparse
import collections
import json
import sys
import time

import zenoh

# A command's size on the wire (core/src/message.rs, RobotCommand: what the bridge expects).
COMMAND_BYTES = 144


def config(args):
    c = zenoh.Config()
    c.insert_json5("mode", '"peer"')
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("scouting/gossip/enabled", "false")
    c.insert_json5("connect/endpoints", json.dumps([args.endpoint]))
    c.insert_json5("listen/endpoints", "[]")
    tls = {}
    if args.ca:
        tls["root_ca_certificate"] = args.ca
    if args.cert:
        tls.update(
            {
                "connect_certificate": args.cert,
                "connect_private_key": args.key,
                "listen_certificate": args.cert,
                "listen_private_key": args.key,
                "enable_mtls": True,
            }
        )
    if tls:
        # The intruder does not check the plant's name: it wants in, whoever listens.
        tls["verify_name_on_connect"] = False
        c.insert_json5("transport/link/tls", json.dumps(tls))
    return c


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--endpoint", required=True)
    p.add_argument("--domain", required=True)
    p.add_argument("--robot", type=int, default=2)
    p.add_argument("--ca")
    p.add_argument("--cert")
    p.add_argument("--key")
    p.add_argument("--seconds", type=float, default=2.0)
    args = p.parse_args()

    received = collections.Counter()
    session = zenoh.open(config(args))
    zid = str(session.zid())
    base = f"cotransport/{args.domain}"
    robot = f"{base}/robot/{args.robot}"

    def on_sample(s):
        key = str(s.key_expr)
        if zid in key:
            return  # its own commands, delivered to its own subscriber
        parts = key.split("/")
        received[parts[3] if len(parts) > 3 and parts[2] == "robot" else key] += 1

    sub = session.declare_subscriber(f"{base}/**", on_sample)
    token = session.liveliness().declare_token(f"{robot}/controller/{zid}")
    publisher = session.declare_publisher(f"{robot}/command/{zid}")

    def answers(key, payload=None):
        n = 0
        for reply in session.get(key, payload=payload, timeout=1.0):
            if reply.ok is not None:
                n += 1
        return n

    admitted = answers(f"{robot}/admit/{zid}", "join")
    history = answers(f"{robot}/history")
    plant_alive = sum(1 for r in session.liveliness().get(f"{base}/plant", timeout=1.0) if r.ok is not None)
    sent = 0
    end = time.monotonic() + args.seconds
    while time.monotonic() < end:
        publisher.put(bytes(COMMAND_BYTES))
        sent += 1
        time.sleep(0.001)
    sub.undeclare()
    token.undeclare()
    session.close()
    json.dump(
        {
            "zid": zid,
            "samples": dict(received),
            "admit_replies": admitted,
            "history_replies": history,
            "plant_token_seen": plant_alive,
            "commands_sent": sent,
        },
        sys.stdout,
    )
    print()


if __name__ == "__main__":
    main()
