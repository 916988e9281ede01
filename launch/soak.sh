#!/usr/bin/env bash
# A chaos soak of the real swarm on this machine: a secured N-robot swarm (8 by
# default) of real processes, learning run after learning run for a given wall
# time, while agents, the world and the coordinator are killed and brought back,
# agents are SIGSTOPped past their lease, asked to leave and rejoin, an intruder
# with a foreign certificate knocks (a cut link between hosts is
# tests/tests/crosshost.rs's). Every exit status, core dump and RSS (every 10 s) is
# recorded and every run's invariants checked; a table at the end (also
# OUT/soak.txt and OUT/soak.json) and a non-zero status on any crash, failed
# invariant, stall or memory growth over the bound.
#
#   launch/soak.sh [--minutes M | --seconds S] [--robots N] [--out DIR] [--every S]
#                  [--faults KIND,...] [--seed N] [--plain] [--rss-growth-mib MIB] ...
#
# `launch/soak.sh --help` lists every option. The binaries come from
# target/release (built here if needed) or $SWARM_BIN.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
for a in "$@"; do
  if [[ "$a" == -h || "$a" == --help ]]; then
    sed -n '2,/^set -e/{/^#/p}' "$0" | sed 's/^# \{0,1\}//'
    exec python3 "$root/launch/soak.py" --help
  fi
done
if [[ -z "${SWARM_BIN:-}" ]]; then
  echo "building (release) if needed..." >&2
  (cd "$root" && cargo build --release --quiet -p sim-world -p robot-agent -p coordinator)
fi
exec python3 "$root/launch/soak.py" "$@"
