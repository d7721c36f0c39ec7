"""A flood of TLS handshakes at a run's Zenoh endpoint (tests/zenoh_tls.rs): --rate new
connections a second for --seconds, each on its own thread (so a slow answer does not slow the
flood), each a TCP connection and a TLS handshake without a client certificate (Python's own
ssl), which the plant's mutual TLS must refuse. Prints one JSON object: the attempts, how many
were refused (an error, an alert or a timeout of 1 s on the handshake or the first read), and
how many got an answer (a Zenoh frame: the plant let one in).

    python3 flood.py --host 169.254.11.1 --port 7447 [--rate 100] [--seconds 5] [--sources N]

--sources N (a loopback target only) spreads the connections over N source addresses,
127.0.1.1 … 127.0.1.N, as a flood from N hosts: the plant's listener penalizes a source whose
handshake failed (vendor/README.md), so one source costs it a handshake a second at most and N
sources cost it up to N.
"""

import argparse
import json
import socket
import ssl
import sys
import threading
import time


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--host", required=True)
    p.add_argument("--port", type=int, required=True)
    p.add_argument("--rate", type=float, default=100.0)
    p.add_argument("--seconds", type=float, default=5.0)
    p.add_argument("--sources", type=int, default=0)
    args = p.parse_args()
    ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_CLIENT)
    ctx.check_hostname = False
    ctx.verify_mode = ssl.CERT_NONE
    lock = threading.Lock()
    counts = {"refused": 0, "answered": 0}

    def attempt(n):
        outcome = "refused"
        source = ("127.0.1.%d" % (1 + n % args.sources), 0) if args.sources else None
        try:
            with socket.create_connection((args.host, args.port), timeout=1.0, source_address=source) as raw:
                with ctx.wrap_socket(raw) as tls:
                    tls.settimeout(1.0)
                    if tls.recv(1):
                        outcome = "answered"
        except (OSError, ssl.SSLError):
            pass
        with lock:
            counts[outcome] += 1

    threads = []
    start = time.monotonic()
    while time.monotonic() - start < args.seconds:
        due = start + len(threads) / args.rate
        time.sleep(max(0.0, due - time.monotonic()))
        t = threading.Thread(target=attempt, args=(len(threads),), daemon=True)
        t.start()
        threads.append(t)
    for t in threads:
        t.join()
    json.dump({"attempts": len(threads), **counts, "seconds": time.monotonic() - start}, sys.stdout)
    print()


if __name__ == "__main__":
    main()
