#!/usr/bin/env python3
"""Watch a running swarm from outside, with nothing of ours but the key names:
the learning curve as each iteration completes, every process's liveliness, and
the faults, from the run's JSON telemetry (README.md, "Telemetry").

    pip install eclipse-zenoh==1.10.2     # the zenoh the binaries are built with
    python examples/watch.py --run NAME [--connect tcp/127.0.0.1:7447]
    python examples/watch.py --run NAME --secure DIR [--connect quic/127.0.0.1:7447]

--secure DIR joins a secured run (`launch/spawn.sh N --secure`, `coordinator certs`)
with the folder's `viewer` certificate: QUIC links only (TLS 1.3), both ends authenticated by
the run's CA; the run's access control lets a viewer hear the telemetry and the
liveliness tokens, nothing else.

launch/spawn.sh prints the run's name and the world's endpoint. The zenoh command
line does the same with `z_sub -k 'swarm/NAME/telemetry/**' -e tcp/127.0.0.1:7447`.
Stops at Ctrl-C, after --seconds, or (--until-done) once the coordinator has left.
With --json it prints one JSON object per line instead of text (for scripts).
"""
import argparse
import json
import signal
import sys
import threading
import time

import zenoh


def parse_args():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--run", required=True, help="the run's name (the key prefix swarm/NAME/)")
    ap.add_argument("--connect", action="append", metavar="ENDPOINT",
                    help="zenoh endpoint to connect to (repeatable) [default: tcp/127.0.0.1:7447]")
    ap.add_argument("--mode", choices=["peer", "client"], default="peer",
                    help="peer: join the run's mesh (default); client: through a router")
    ap.add_argument("--seconds", type=float, help="stop after this many seconds")
    ap.add_argument("--until-done", action="store_true",
                    help="stop once the coordinator has left (the run is over)")
    ap.add_argument("--json", action="store_true", help="one JSON object per line")
    ap.add_argument("--secure", metavar="DIR",
                    help="join a secured run with DIR's viewer certificate (made by coordinator certs)")
    return ap.parse_args()


def secure(conf, folder, run, endpoints):
    """TLS with the viewer's certificate of `folder`, as the binaries' --secure
    does (bus::secure::apply); the endpoints written quic/..., a tcp/ one refused."""
    from pathlib import Path
    d = Path(folder)
    manifest = d / "swarm.json"
    try:
        m = json.loads(manifest.read_text())
    except (OSError, ValueError) as e:
        sys.exit(f"--secure {folder}: cannot read {manifest} ({e}); make the folder with "
                 f"`coordinator certs --run {run} --robots N --out {folder}`")
    if m.get("run") != run:
        sys.exit(f"--secure {folder}: its certificates are for run `{m.get('run')}`, not `{run}`")
    files = {"ca": d / "ca.pem", "cert": d / "viewer.pem", "key": d / "viewer.key"}
    for what, f in files.items():
        if not f.is_file():
            sys.exit(f"--secure {folder}: {f} is missing (the run's {what})")
    out = []
    for e in endpoints:
        if e.startswith("tcp/"):
            sys.exit(f"--connect {e}: a secured run accepts only QUIC links; write quic/{e[4:]}")
        out.append(e)
    conf.insert_json5("transport/link/protocols", '["quic"]')
    conf.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(str(files["ca"])))
    for side in ["listen", "connect"]:
        conf.insert_json5(f"transport/link/tls/{side}_certificate", json.dumps(str(files["cert"])))
        conf.insert_json5(f"transport/link/tls/{side}_private_key", json.dumps(str(files["key"])))
    conf.insert_json5("transport/link/tls/enable_mtls", "true")
    conf.insert_json5("transport/link/tls/verify_name_on_connect", "true")
    return out


def main():
    args = parse_args()
    run = args.run
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(args.mode))
    scheme = "quic" if args.secure else "tcp"
    endpoints = args.connect or [f"{scheme}/127.0.0.1:7447"]
    if args.secure:
        if args.mode != "peer":
            sys.exit("--secure works in peer mode only (a router would speak for everyone)")
        endpoints = secure(conf, args.secure, run, endpoints)
    conf.insert_json5("connect/endpoints", json.dumps(endpoints))
    if args.mode == "peer":
        # Peers do not relay: the agents must be able to reach us directly.
        conf.insert_json5("listen/endpoints", json.dumps([f"{scheme}/127.0.0.1:0"]))
    conf.insert_json5("scouting/multicast/enabled", "false")

    lock = threading.Lock()
    done = threading.Event()
    seen_coordinator = False

    def say(kind, data, text):
        with lock:
            if args.json:
                print(json.dumps({"kind": kind, **data}), flush=True)
            else:
                print(text, flush=True)

    def on_row(sample):
        try:
            row = json.loads(sample.payload.to_bytes())
        except ValueError:
            return
        if row.get("v") != 1:
            return
        holders = ", ".join(f"{r}: {len(ps)}" for r, ps in sorted(row["holders"].items(), key=lambda kv: int(kv[0])))
        say("iteration", row,
            f"iteration {row['iteration']:4d}  best {row['best']:.4f}  mean {row['mean']:.4f}  "
            f"worst {row['worst']:.4f}  best so far {row['best_so_far']:.4f}  "
            f"{row['evaluations']} evaluations  particles by robot {{{holders}}}")

    def on_fault(sample):
        try:
            f = json.loads(sample.payload.to_bytes())
        except ValueError:
            return
        say("fault", f, f"fault ({f.get('source')}): {f.get('detail')}")

    def on_alive(sample):
        nonlocal seen_coordinator
        parts = str(sample.key_expr).split("/")  # swarm/<run>/alive/<role>/<id>
        if len(parts) != 5:
            return
        role, ident = parts[3], parts[4]
        up = sample.kind == zenoh.SampleKind.PUT
        say("alive", {"role": role, "id": int(ident), "alive": up},
            f"{role} {ident} {'alive' if up else 'gone'}")
        if role == "coordinator":
            if up:
                seen_coordinator = True
            elif args.until_done and seen_coordinator:
                done.set()

    session = zenoh.open(conf)
    subs = [
        session.declare_subscriber(f"swarm/{run}/telemetry/iteration", on_row),
        session.declare_subscriber(f"swarm/{run}/telemetry/fault", on_fault),
        session.liveliness().declare_subscriber(f"swarm/{run}/alive/**", on_alive, history=True),
    ]
    signal.signal(signal.SIGINT, lambda *_: done.set())
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    deadline = None if args.seconds is None else time.monotonic() + args.seconds
    while not done.is_set():
        if deadline is not None and time.monotonic() > deadline:
            break
        done.wait(0.1)
    try:
        for s in subs:
            s.undeclare()
        session.close()
    except zenoh.ZError as e:
        # Everything was seen; closing can time out when the run's processes
        # went first (a QUIC link's close waits for a peer that is gone).
        print(f"watch.py: closing the session: {e}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
