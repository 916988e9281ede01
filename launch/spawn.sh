#!/usr/bin/env bash
# Starts a distributed run on this machine: one sim-world, N robot-agents and the
# coordinator, each a separate process talking over zenoh on loopback.
#
#   launch/spawn.sh N [--run NAME] [--out DIR] [--port P] [--realtime] [--view [ADDR]]
#                     [--secure [DIR]] [--away S] [--join S] [coordinator run options...]
#
# With no options, N robots run the limited-time experiment of SPEC §7
# (experiments/limited-time.toml: Np 24, Ni 30, te 20 s, Nre 1). Options after N are
# passed to `coordinator run`, e.g. `launch/spawn.sh 8 --population 24 --iterations 10`.
# One log per process goes to DIR/logs/. Kill any agent with `kill PID` (or -9)
# while it runs: the swarm heals. Kill the world and start it again with the
# command printed at the start: the run resumes. Kill the coordinator: learning goes
# on, and the printed `coordinator attach` command collects the results. Ctrl-C
# stops everything. --realtime paces the world to the wall clock (sim-world
# --realtime): a rehearsal of a run on real robots, at robot pace (a 20 s
# evaluation takes 20 s). --view serves the live view of the run (the arena, the
# agents, the curve, the faults) on ADDR (default 127.0.0.1:8080) and prints its
# address; examples/watch.py --run NAME --connect ENDPOINT reads the same
# telemetry. --port fixes the world's port (default: a free one). --secure makes
# the run's certificates in DIR (default OUT/certs; `coordinator certs`) and runs
# every process with --secure DIR: QUIC links only (TLS 1.3), mutual authentication, and the
# run's deny-by-default access control. A battery swap (SPEC §9.3, in either
# schedule): `kill -TERM PID` of an agent,
# or `coordinator leave --run NAME --robot K` from any host of the bus, is
# a planned leave (its particles adopted, its robot out of the arena), and after
# --away S seconds (default 5) a new process started with --rejoin brings the
# robot back; an agent that leaves by the experiment's [[leave]] (or --leave
# ROBOT,AT_S,FOR_S) comes back the same way. With `--max-robots M`, robots
# N..M-1 may join the run while it learns: --join S
# starts their agents S seconds after the others (without it, start one by hand
# with the printed command); each is handed its share of the particles. The
# script exits with the coordinator's status.
set -euo pipefail

usage() { sed -n '2,/^set -e/{/^#/p}' "$0" | sed 's/^# \{0,1\}//'; exit 2; }
[[ $# -ge 1 ]] || usage
[[ "$1" =~ ^[0-9]+$ && "$1" -ge 1 ]] || { echo "spawn.sh: N must be a number of robots ≥ 1, got '$1'" >&2; usage; }
n=$1; shift
root=$(cd "$(dirname "$0")/.." && pwd)
run="spawn-$$"
out=""
world_flags=()
pass=()
view=""
port=""
secure=""
away=5""
join=""
while [[ $# -gt 0 ]]; do
  case "$1" in
    --run) run=$2; shift 2 ;;
    --out) out=$2; shift 2 ;;
    --realtime) world_flags+=(--realtime); shift ;;
    --port) port=$2; shift 2 ;;
    --view)
      if [[ $# -ge 2 && "$2" =~ ^[^-].*:[0-9]+$ ]]; then view=$2; shift 2; else view=127.0.0.1:8080; shift; fi ;;
    --secure)
      if [[ $# -ge 2 && "$2" != -* ]]; then secure=$2; shift 2; else secure=auto; shift; fi ;;
    --away)
      [[ $# -ge 2 && "$2" =~ ^[0-9]+([.][0-9]+)?$ ]] || { echo "spawn.sh: --away needs a number of seconds" >&2; exit 2; }
      away=$2; shift 2 ;;
    --join)
      [[ $# -ge 2 && "$2" =~ ^[0-9]+([.][0-9]+)?$ ]] || { echo "spawn.sh: --join needs a number of seconds" >&2; exit 2; }
      join=$2; shift 2 ;;
    -h|--help) usage ;;
    *) pass+=("$1"); shift ;;
  esac
done
out=${out:-runs/$run}
# Robots that may join (`--max-robots M` among the coordinator's options).
max=$n
for ((k = 0; k < ${#pass[@]}; k++)); do
  case "${pass[$k]}" in
    --max-robots) max=${pass[$((k + 1))]:-$n} ;;
    --max-robots=*) max=${pass[$k]#--max-robots=} ;;
  esac
done
[[ "$max" =~ ^[0-9]+$ ]] || { echo "spawn.sh: --max-robots needs a number of robots, got '$max'" >&2; exit 2; }
if [[ -n "$join" && "$max" -le "$n" ]]; then
  echo "spawn.sh: --join starts the robots that may join: give --max-robots M (more than $n)" >&2; exit 2
fi
bin=${SWARM_BIN:-$root/target/release}
if [[ -z "${SWARM_BIN:-}" ]]; then
  echo "building (release) if needed..." >&2
  (cd "$root" && cargo build --release --quiet -p sim-world -p robot-agent -p coordinator)
fi
# A free port for the world, so several runs can share the machine.
if [[ -z "$port" ]]; then
  port=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])' 2>/dev/null || echo 7447)
fi
mkdir -p "$out/logs"
scheme=tcp
secure_flags=()
if [[ -n "$secure" ]]; then
  [[ "$secure" == auto ]] && secure="$out/certs"
  "$bin/coordinator" certs --run "$run" --robots "$(( max > n ? max : n ))" --out "$secure" >&2
  scheme=quic
  secure_flags=(--secure "$secure")
fi
endpoint="$scheme/127.0.0.1:$port"
# Fewer zenoh threads per process: many processes share few cores.
export ZENOH_RUNTIME=${ZENOH_RUNTIME:-'(rx: (handover: app), acc: (handover: app), tx: (handover: app))'}
pids=()
cleanup() { for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done; }
trap 'cleanup; exit 130' INT TERM
trap cleanup EXIT

"$bin/sim-world" --run "$run" --listen "$endpoint" "${world_flags[@]}" "${secure_flags[@]}" >"$out/logs/world.log" 2>&1 &
pids+=($!); echo "world     pid $! (log $out/logs/world.log)"
# One agent and, after a planned leave (exit status 3), the process that brings
# its robot back (--rejoin), as many times as it leaves.
agent() {
  local i=$1 pid status rejoin=()
  : >"$out/logs/agent-$i.log"
  while true; do
    "$bin/robot-agent" --run "$run" --id "$i" --connect "$endpoint" "${secure_flags[@]}" "${rejoin[@]}" >>"$out/logs/agent-$i.log" 2>&1 &
    pid=$!
    trap 'kill "$pid" 2>/dev/null; exit 143' TERM INT
    echo "agent $i   pid $pid (log $out/logs/agent-$i.log)${rejoin:+, back in the run}"
    wait "$pid" && status=0 || status=$?
    [[ $status -eq 3 ]] || exit "$status"
    echo "agent $i left the run (a planned leave); a new process brings robot $i back in $away s" >&2
    sleep "$away"
    rejoin=(--rejoin)
  done
}
agents=()
for ((i = 0; i < n; i++)); do
  agent "$i" &
  pids+=($!); agents+=($!)
done
if [[ -n "$join" ]]; then
  for ((i = n; i < max; i++)); do
    ( sleep "$join"; echo "agent $i joins the run"; agent "$i" ) &
    pids+=($!); agents+=($!)
  done
fi
if [[ ${#pass[@]} -eq 0 ]]; then
  pass=(--config "$root/experiments/limited-time.toml")
fi
view_flags=()
if [[ -n "$view" ]]; then
  view_flags=(--view "$view")
fi
if [[ -n "$secure" ]]; then
  echo "run $run, world endpoint $endpoint, secured with $secure (watch it: $bin/coordinator view --run $run --connect $endpoint --secure $secure)"
else
  echo "run $run, world endpoint $endpoint (watch it: examples/watch.py --run $run --connect $endpoint)"
fi
set +e
"$bin/coordinator" run --transport zenoh --run "$run" --connect "$endpoint" --robots "$n" \
  --out "$out" "${view_flags[@]}" "${secure_flags[@]}" "${pass[@]}" 2> >(tee "$out/logs/coordinator.log" >&2) &
coordinator=$!
pids+=($coordinator); echo "coordinator pid $coordinator (log $out/logs/coordinator.log)"
if [[ -n "$view" ]]; then
  echo "live view: http://$view/ (open it in a browser; it stays up after the run until Ctrl-C)"
fi
echo "restart a killed world:        $bin/sim-world --run $run --listen $endpoint ${world_flags[*]} ${secure_flags[*]} >>$out/logs/world.log 2>&1 &"
echo "rehearse a battery swap:       kill -TERM <agent pid>, or $bin/coordinator leave --run $run --robot K --connect $endpoint ${secure_flags[*]}"
echo "                               (it leaves, and is back in $away s)"
echo "bring a killed agent K back:   $bin/robot-agent --run $run --id K --connect $endpoint ${secure_flags[*]} --rejoin >>$out/logs/agent-K.log 2>&1 &"
if [[ "$max" -gt "$n" ]]; then
  echo "add robot K (ids $n to $((max - 1))):  $bin/robot-agent --run $run --id K --connect $endpoint ${secure_flags[*]} >>$out/logs/agent-K.log 2>&1 &"
fi
echo "re-attach a killed coordinator: $bin/coordinator attach --run $run --connect $endpoint --out $out ${secure_flags[*]}"
wait $coordinator
status=$?
if [[ $status -ge 128 ]]; then
  echo "spawn.sh: the coordinator died (status $status); learning goes on. Collect the results with" >&2
  echo "  $bin/coordinator attach --run $run --connect $endpoint --out $out ${secure_flags[*]}" >&2
  echo "spawn.sh: waiting for the agents to finish (they wait for a coordinator, then leave)..." >&2
  wait "${agents[@]}" 2>/dev/null
fi
set -e
exit $status
