#!/usr/bin/env python3
"""A chaos soak of the real swarm (run it through launch/soak.sh).

Runs a secured swarm of real processes (one sim-world, N robot-agents, the
coordinator) on this machine for a given wall time, learning run after learning
run, in the asynchronous schedule (SPEC §9.1) so that a restarted agent rejoins
its run (SPEC §9.3). At random times (exponential gaps, mean --every seconds,
one fault at a time, each recovered before the next) it:

  agent-kill        SIGKILLs an agent, and starts it again with --rejoin;
  world-kill        SIGKILLs the world, and starts it again (the run resumes);
  coordinator-kill  SIGKILLs the coordinator, and collects the run with
                    `coordinator attach`;
  agent-stop        SIGSTOPs an agent past its liveliness lease, then SIGCONTs
                    it: the woken agent must leave with an error, and is started
                    again with --rejoin;
  leave             asks a robot to leave with `coordinator leave` (a battery
                    swap): the agent ends with the status of a planned leave,
                    and a new process brings it back;
  knock             an outside client with a foreign run's certificates asks a
                    robot to leave: it must be refused, and the robot stays;
  join              starts the agent of a robot that was not in the run's start
                    (each run may hold N + 1, `--max-robots`): it joins, is
                    handed its share of the particles, and from then on takes
                    its part of the other faults (once per run).

A cut link between hosts is not among them: tests/tests/crosshost.rs cuts one
in a routed three-namespace network.

It records every process's exit status, any core dump, the RSS of every
process every 10 s, and checks each run's invariants: the coordinator ended
well and wrote summary.json; every particle is held once; the evaluation count
is exact (Np·Ni·(Nre+1), plus one re-evaluation per particle handed back at a
rejoin); no fault but those the soak caused. At the end it prints a table
(also OUT/soak.json) and exits non-zero on any crash, unexpected exit, failed
invariant, stall, refused knock that got in, or RSS growth over the bound.

Only the standard library; Linux (/proc).
"""

import argparse
import json
import math
import os
import random
import resource
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

KINDS = [
    "agent-kill",
    "world-kill",
    "coordinator-kill",
    "agent-stop",
    "leave",
    "knock",
    "join",
]
CRASH_SIGNALS = {
    signal.SIGSEGV,
    signal.SIGABRT,
    signal.SIGILL,
    signal.SIGBUS,
    signal.SIGFPE,
    signal.SIGSYS,
    signal.SIGTRAP,
}
PLANNED_LEAVE = 3  # robot-agent's exit status after a planned leave


def parse_args():
    p = argparse.ArgumentParser(
        prog="launch/soak.sh",
        description=__doc__.split("\n\n")[1],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Example: launch/soak.sh --minutes 60 --out runs/soak-1h",
    )
    g = p.add_mutually_exclusive_group()
    g.add_argument("--minutes", type=float, help="wall time of the soak")
    g.add_argument("--seconds", type=float, help="wall time of the soak (default 180)")
    p.add_argument("--robots", type=int, default=8, help="robots per run (default 8)")
    p.add_argument("--out", type=Path, help="soak folder (default runs/soak-PID)")
    p.add_argument("--seed", type=int, default=1, help="seed of the fault schedule (default 1)")
    p.add_argument(
        "--every",
        type=float,
        default=12.0,
        help="mean seconds between faults (default 12)",
    )
    p.add_argument(
        "--faults",
        default=",".join(KINDS),
        help="comma-separated fault kinds to inject (default: all)",
    )
    p.add_argument("--population", type=int, default=24, help="Np per run (default 24)")
    p.add_argument("--iterations", type=int, default=6, help="Ni per run (default 6)")
    p.add_argument("--eval-span", type=float, default=4.0, help="te, s (default 4)")
    p.add_argument(
        "--plain", action="store_true", help="no --secure (and no knock): a plain bus"
    )
    p.add_argument(
        "--rss-growth-mib",
        type=float,
        default=32.0,
        help="RSS growth bound per process, MiB, from its first sample after the warm-up to "
        "its largest (default 32; see the README's soak section for why)",
    )
    p.add_argument(
        "--warmup",
        type=float,
        default=20.0,
        help="seconds of a process's life before its RSS counts (default 20)",
    )
    p.add_argument(
        "--bin",
        type=Path,
        default=None,
        help="folder of sim-world, robot-agent and coordinator (default $SWARM_BIN or "
        "target/release)",
    )
    a = p.parse_args()
    a.wall = (a.minutes * 60 if a.minutes is not None else a.seconds) or 180.0
    if a.robots < 2:
        p.error("--robots must be at least 2 (a fault needs someone to adopt)")
    if a.every <= 0 or not math.isfinite(a.every):
        p.error("--every must be a positive number of seconds")
    a.kinds = [k.strip() for k in a.faults.split(",") if k.strip()]
    for k in a.kinds:
        if k not in KINDS:
            p.error(f"--faults: unknown kind `{k}` (kinds: {', '.join(KINDS)})")
    if a.plain and "knock" in a.kinds:
        a.kinds.remove("knock")
    return a


def free_port():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def rss_kib(pid):
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def child_setup():
    # Core dumps on (the soak looks for them), and a process group of its own
    # so that the soak's signals reach only the process meant.
    resource.setrlimit(resource.RLIMIT_CORE, (resource.RLIM_INFINITY, resource.RLIM_INFINITY))
    os.setpgrp()


class Proc:
    def __init__(self, soak, kind, name, cmd, folder, robot=None):
        self.kind, self.name, self.robot = kind, name, robot
        self.log = folder / "logs" / f"{name}.log"
        self.out = folder / "logs" / f"{name}.out"
        self.started = time.monotonic()
        self.samples = []  # (seconds of life, KiB)
        self.injected = None  # the fault the soak sent it, if any
        self.rejoiner = False
        self.role = name
        self.status = None
        self.reported = False
        with open(self.log, "ab") as log, open(self.out, "ab") as out:
            self.popen = subprocess.Popen(
                cmd,
                stdout=out,
                stderr=log,
                stdin=subprocess.DEVNULL,
                cwd=folder,
                preexec_fn=child_setup,
                env=soak.env,
            )
        self.pid = self.popen.pid
        soak.say(f"  start {name} pid {self.pid}")

    def alive(self):
        return self.status is None

    def poll(self):
        if self.status is None:
            self.status = self.popen.poll()
        return self.status

    def signal(self, sig):
        # Never a process already reaped: its pid may be another's now.
        if self.poll() is None:
            try:
                os.kill(self.pid, sig)
            except ProcessLookupError:
                pass

    def sample(self):
        kib = rss_kib(self.pid)
        if kib is not None:
            self.samples.append((time.monotonic() - self.started, kib))

    def growth_kib(self, warmup):
        warm = [k for t, k in self.samples if t >= warmup]
        if len(warm) < 2:
            return None
        return max(warm) - warm[0]


class Soak:
    def __init__(self, a):
        self.a = a
        root = Path(__file__).resolve().parent.parent
        self.root = root
        self.bin = (a.bin or Path(os.environ.get("SWARM_BIN", root / "target/release"))).resolve()
        for b in ["sim-world", "robot-agent", "coordinator"]:
            if not (self.bin / b).exists():
                sys.exit(f"soak: no {self.bin / b} (build it, or give --bin)")
        self.out = (a.out or Path(f"runs/soak-{os.getpid()}")).resolve()
        self.out.mkdir(parents=True, exist_ok=True)
        self.rng = random.Random(a.seed)
        self.env = dict(os.environ)
        # Few zenoh threads per process: many processes share few cores.
        self.env.setdefault(
            "ZENOH_RUNTIME", "(rx: (handover: app), acc: (handover: app), tx: (handover: app))"
        )
        self.env["NO_COLOR"] = "1"
        self.procs = []  # every process the soak started
        self.commands = []  # every leave or knock command it started
        self.runs = []  # per run: its record
        self.faults = {k: {"injected": 0, "survived": 0} for k in KINDS}
        self.failures = []
        self.t0 = time.monotonic()
        # One schedule of faults over the whole soak, whatever the runs' lengths.
        self.next_fault = self.t0 + self.rng.expovariate(1 / a.every)
        self.journal = open(self.out / "soak.log", "a")

    def say(self, text):
        line = f"[{time.monotonic() - self.t0:7.1f} s] {text}"
        print(line, flush=True)
        self.journal.write(line + "\n")
        self.journal.flush()

    def fail(self, run, text):
        self.say(f"FAIL {text}")
        self.failures.append(text)
        if run is not None:
            run["problems"].append(text)

    def left(self):
        return self.a.wall - (time.monotonic() - self.t0)

    # ---- one run ---------------------------------------------------------
    def start_run(self, k):
        a = self.a
        name = f"soak{os.getpid()}-{k}"
        folder = self.out / f"run-{k}"
        (folder / "logs").mkdir(parents=True, exist_ok=True)
        port = free_port()
        run = {
            "index": k,
            "name": name,
            "folder": str(folder),
            "faults": [],
            "problems": [],
            "rejoins": 0,
            "attached": False,
            "outcome": None,
            "wall_s": None,
        }
        # With joins, a robot that was not in the start may join each run.
        run["joiner"] = a.robots if "join" in a.kinds else None
        run["joined"] = False
        most = a.robots + (1 if run["joiner"] is not None else 0)
        scheme = "tcp" if a.plain else "quic"
        run["endpoint"] = f"{scheme}/127.0.0.1:{port}"
        run["secure"] = []
        if not a.plain:
            certs = folder / "certs"
            subprocess.run(
                [str(self.bin / "coordinator"), "certs", "--run", name, "--robots", str(most),
                 "--out", str(certs)],
                check=True, capture_output=True,
            )
            run["secure"] = ["--secure", str(certs)]
        run["procs"] = {}  # role -> the process now in it
        run["all"] = []  # every process of the run
        run["pending"] = []  # (at, action, detail)
        run["commands"] = []  # (process, action, robot, fault, log): a leave or a knock under way
        run["t0"] = time.monotonic()
        run["out"] = folder / "out"
        self.say(f"run {k}: {name} on {run['endpoint']} ({a.robots} robots, Np {a.population}, "
                 f"Ni {a.iterations}, te {a.eval_span} s)")
        self.start_world(run)
        for i in range(a.robots):
            self.start_agent(run, i, rejoin=False)
        cmd = [str(self.bin / "coordinator"), "run", "-q", "--transport", "zenoh", "--run", name,
               "--connect", run["endpoint"], "--robots", str(a.robots), "--out", str(run["out"]),
               "--config", str(self.root / "experiments/limited-time.toml"),
               "--schedule", "asynchronous", "--population", str(a.population),
               "--iterations", str(a.iterations), "--eval-span", str(a.eval_span),
               "--final-evals", "3", "--final-span", "4", "--seed", str(1000 + k),
               "--patience", "60", "--max-robots", str(most)] + run["secure"]
        p = Proc(self, "coordinator", "coordinator", cmd, folder)
        p.role = "coordinator"
        self.add(run, "coordinator", p)
        return run

    def add(self, run, role, p):
        """Starts tracking `p`, the process now in `role` (`world`, `agent-K`, `coordinator`)."""
        self.procs.append(p)
        run["procs"][role] = p
        run["all"].append(p)

    def again(self, run, role):
        n = sum(1 for p in run["all"] if p.role == role)
        return role if n == 0 else f"{role}-again{n}"

    def start_world(self, run):
        cmd = [str(self.bin / "sim-world"), "--run", run["name"], "--patience", "60"]
        cmd += ["--listen", run["endpoint"]]
        p = Proc(self, "world", self.again(run, "world"), cmd + run["secure"], Path(run["folder"]))
        p.role = "world"
        self.add(run, "world", p)

    def start_agent(self, run, i, rejoin, joiner=False):
        # A process that comes back just as the run ends finds no world: it
        # gives up after its patience, which the soak accepts (see `exited`).
        # A joiner (an id past the start's) comes in as a rejoiner does, by
        # its id alone (no --rejoin).
        late = rejoin or joiner
        cmd = [str(self.bin / "robot-agent"), "--run", run["name"], "--id", str(i), "--connect",
               run["endpoint"], "--patience", "30" if late else "60"] + run["secure"]
        if rejoin:
            cmd.append("--rejoin")
        role = f"agent-{i}"
        p = Proc(self, "agent", self.again(run, role), cmd, Path(run["folder"]), robot=i)
        p.role = role
        p.rejoiner = late
        self.add(run, role, p)

    def inject(self, run):
        a = self.a
        kinds = list(a.kinds)
        if run["attached"] and "coordinator-kill" in kinds:
            kinds.remove("coordinator-kill")  # one kill of the coordinator per run
        if run["joined"] and "join" in kinds:
            kinds.remove("join")  # one join per run
        if not kinds:
            return
        procs = run["procs"]
        robots = range(a.robots + (1 if run["joined"] else 0))
        alive = [i for i in robots if procs[f"agent-{i}"].alive()]
        if not alive:
            return
        kind = self.rng.choice(kinds)
        robot = self.rng.choice(alive)
        now = time.monotonic()
        self.faults[kind]["injected"] += 1
        fault = {"kind": kind, "at_s": round(now - run["t0"], 1), "robot": None, "survived": None}
        run["faults"].append(fault)
        if kind == "agent-kill":
            p = procs[f"agent-{robot}"]
            fault["robot"] = robot
            p.injected = kind
            p.signal(signal.SIGKILL)
            self.say(f"  fault: SIGKILL agent {robot} (pid {p.pid})")
            run["pending"].append((now + self.rng.uniform(1, 3), "agent", robot, fault))
        elif kind == "world-kill":
            p = procs["world"]
            p.injected = kind
            p.signal(signal.SIGKILL)
            self.say(f"  fault: SIGKILL the world (pid {p.pid})")
            run["pending"].append((now + self.rng.uniform(0.5, 2), "world", None, fault))
        elif kind == "coordinator-kill":
            p = procs["coordinator"]
            p.injected = kind
            p.signal(signal.SIGKILL)
            self.say(f"  fault: SIGKILL the coordinator (pid {p.pid})")
            run["pending"].append((now + self.rng.uniform(0.5, 2), "attach", None, fault))
        elif kind == "agent-stop":
            p = procs[f"agent-{robot}"]
            fault["robot"] = robot
            p.injected = kind
            p.signal(signal.SIGSTOP)
            self.say(f"  fault: SIGSTOP agent {robot} (pid {p.pid}) for 3 s, past its 1 s lease")
            run["pending"].append((now + 3.0, "cont", robot, fault))
        elif kind == "leave":
            p = procs[f"agent-{robot}"]
            fault["robot"] = robot
            p.injected = kind
            self.say(f"  fault: coordinator leave --robot {robot}")
            self.command(run, "leave", robot, fault, [
                str(self.bin / "coordinator"), "leave", "--run", run["name"], "--robot",
                str(robot), "--connect", run["endpoint"], "--patience", "20"] + run["secure"])
        elif kind == "join":
            robot = run["joiner"]
            fault["robot"] = robot
            run["joined"] = True
            self.say(f"  fault: agent {robot} joins the run (not in its start)")
            self.start_agent(run, robot, rejoin=False, joiner=True)
            run["rejoins"] += 1
            # Checked with the run: its join listed and its particles counted.
            self.survived(fault)
        elif kind == "knock":
            foreign = self.out / "foreign-certs"
            if not foreign.exists():
                subprocess.run(
                    [str(self.bin / "coordinator"), "certs", "--run", "intruder", "--robots", "1",
                     "--out", str(foreign)], check=True, capture_output=True,
                )
            fault["robot"] = robot
            self.say(f"  fault: an intruder with foreign certificates asks robot {robot} to leave")
            self.command(run, "knock", robot, fault, [
                str(self.bin / "coordinator"), "leave", "--run", run["name"], "--robot",
                str(robot), "--connect", run["endpoint"], "--patience", "5", "--secure",
                str(foreign)])

    def command(self, run, action, robot, fault, cmd):
        """Starts a `coordinator leave` (a leave or a knock) without waiting for
        it: the loop goes on watching the run's processes while it runs, and
        `command_done` judges it when it ends."""
        n = len(run["faults"])
        log = Path(run["folder"]) / "logs" / f"{action}-{robot}-{n}.log"
        with open(log, "w") as f:
            proc = subprocess.Popen(cmd, stdout=f, stderr=subprocess.STDOUT, env=self.env)
        run["commands"].append((proc, action, robot, fault, log))
        self.commands.append(proc)

    def command_done(self, run, action, robot, fault, code, log):
        """What a finished leave or knock command says about the swarm."""
        p = run["procs"][f"agent-{robot}"]
        text = log.read_text(errors="replace").strip()
        if action == "leave":
            if code != 0 and p.poll() == PLANNED_LEAVE and p.injected == "leave":
                # The robot left as asked (its process ended with the planned
                # leave's status) but the command did not see its notice.
                self.say(f"    robot {robot} left as asked, but `coordinator leave` did not see its "
                         f"notice: {text.splitlines()[-1:]} (log {log})")
                run["leave_unseen"] = run.get("leave_unseen", 0) + 1
            elif code != 0 and p.poll() == 0:
                # The run ended (the agent with it, normally) before the
                # request took effect: nothing left to leave.
                self.say(f"    leave of robot {robot} came as the run ended: {text.splitlines()[-1:]}")
                p.injected = None
                fault["survived"] = True
                fault["refused"] = True
                self.faults["leave"]["survived"] += 1
            elif code != 0:
                # Refused for a reason it names (e.g. the run is in its final
                # test, or the robot already left): not a failure of the swarm
                # if the robot is still running.
                self.say(f"    leave refused: {text.splitlines()[-1:]} (log {log})")
                p.injected = None
                fault["survived"] = p.poll() is None
                fault["refused"] = True
                if fault["survived"]:
                    self.faults["leave"]["survived"] += 1
                else:
                    self.fail(run, f"run {run['index']}: leave of robot {robot} refused and its agent gone")
            else:
                run["pending"].append((time.monotonic() + 60, "left", robot, fault))
        elif code == 0:
            self.fail(run, f"run {run['index']}: the intruder's leave was obeyed: {text[-300:]}")
            fault["survived"] = False
        elif code < 0:
            self.fail(run, f"run {run['index']}: the knocking process died of signal {-code}")
            fault["survived"] = False
        else:
            run["pending"].append((time.monotonic() + 2, "knocked", robot, fault))

    def calm(self, run):
        """Whether a fault may come now: nothing pending, the run going on."""
        return (
            not run["pending"]
            and not run["commands"]
            and run["procs"]["coordinator"].poll() is None
            and self.world_running(run)
        )

    def world_running(self, run):
        """Whether the current world process is up and has started (or resumed) the run."""
        world = run["procs"]["world"]
        if world.poll() is not None or not world.log.exists():
            return False
        return b"agents alive: starting" in world.log.read_bytes()

    def survived(self, fault):
        if fault["survived"] is None:
            fault["survived"] = True
            self.faults[fault["kind"]]["survived"] += 1

    def step(self, run):
        """Polls the run's processes and carries out what is due; True when the run is over."""
        now = time.monotonic()
        procs = run["procs"]
        due = [x for x in run["pending"] if x[0] <= now]
        run["pending"] = [x for x in run["pending"] if x[0] > now]
        over = procs["coordinator"].poll() == 0 or procs["world"].poll() == 0
        for at, action, robot, fault in due:
            if action == "agent" and any(c[2] == robot for c in run["commands"]):
                # A `coordinator leave` for this robot still runs: a new
                # process now would be asked to leave too. After it ends.
                run["pending"].append((now + 0.5, action, robot, fault))
                continue
            if action in ("agent", "world") and over:
                # The run ended before the restart was due: nothing to come back to.
                self.say(f"  no restart of {action} {'' if robot is None else robot}: the run is over")
                self.survived(fault)
            elif action == "agent":
                self.start_agent(run, robot, rejoin=True)
                run["rejoins"] += 1
                self.survived(fault)
            elif action == "world":
                self.start_world(run)
                self.survived(fault)
            elif action == "attach":
                cmd = [str(self.bin / "coordinator"), "attach", "--run", run["name"], "--connect",
                       run["endpoint"], "--out", str(run["out"]), "--patience", "60"] + run["secure"]
                p = Proc(self, "coordinator", self.again(run, "coordinator").replace(
                    "coordinator-again", "attach"), cmd, Path(run["folder"]))
                p.role = "coordinator"
                self.add(run, "coordinator", p)
                run["attached"] = True
                self.survived(fault)
            elif action == "cont":
                p = procs[f"agent-{robot}"]
                p.signal(signal.SIGCONT)
                # It must notice that it slept past its lease and leave.
                run["pending"].append((now + 30, "stopped-left", robot, fault))
            elif action == "stopped-left":
                p = procs[f"agent-{robot}"]
                if p.poll() is None and p.injected == "agent-stop":
                    self.fail(run, f"run {run['index']}: agent {robot} woken after its lease did not leave in 30 s")
                    fault["survived"] = False
                    p.injected = "agent-stop-stuck"
                    p.signal(signal.SIGKILL)
            elif action == "left":
                p = procs[f"agent-{robot}"]
                if p.poll() is None and p.injected == "leave":
                    self.fail(run, f"run {run['index']}: agent {robot} asked to leave still runs 60 s later")
                    fault["survived"] = False
            elif action == "knocked":
                p = procs[f"agent-{robot}"]
                if p.poll() == PLANNED_LEAVE and p.injected is None:
                    self.fail(run, f"run {run['index']}: robot {robot} left at the intruder's knock")
                    fault["survived"] = False
                else:
                    self.survived(fault)
        # Leaves and knocks that ended.
        running = []
        for c in run["commands"]:
            code = c[0].poll()
            if code is None:
                running.append(c)
            else:
                self.command_done(run, c[1], c[2], c[3], code, c[4])
        run["commands"] = running
        # Exits.
        for p in list(run["all"]):
            if p.reported or p.poll() is None:
                continue
            p.reported = True
            self.exited(run, p)
        busy = run["pending"] or run["commands"] or any(p.alive() for p in run["all"])
        return not busy

    def exited(self, run, p):
        s = p.status
        what = f"exit {s}" if s >= 0 else f"signal {signal.Signals(-s).name}"
        self.say(f"  {p.name} (pid {p.pid}) ended: {what}")
        cores = [c for c in Path(run["folder"]).glob("core*") if c.is_file()]
        for c in cores:
            self.fail(run, f"run {run['index']}: core dump {c}")
            c.rename(c.with_name(f"{c.name}.seen"))
        if s < 0 and -s in CRASH_SIGNALS:
            self.fail(run, f"run {run['index']}: {p.name} crashed ({what}); log {p.log}")
            return
        inj = p.injected
        if inj in ("agent-kill", "world-kill", "coordinator-kill") and s == -signal.SIGKILL:
            return
        if inj in ("agent-stop-stuck", "stall"):
            return  # already a failure of its own
        if p.kind == "agent" and inj == "agent-stop" and s > 0:
            # Woke past its lease and found itself declared dead: it left with
            # an error, as it must. Back in.
            run["pending"] = [x for x in run["pending"] if not (x[1] == "stopped-left" and x[2] == p.robot)]
            fault = next(f for f in reversed(run["faults"]) if f["kind"] == inj and f["robot"] == p.robot)
            run["pending"].append((time.monotonic() + self.rng.uniform(0.5, 2), "agent", p.robot, fault))
            return
        if p.kind == "agent" and inj == "leave" and s == PLANNED_LEAVE:
            run["pending"] = [x for x in run["pending"] if not (x[1] == "left" and x[2] == p.robot)]
            fault = next(f for f in reversed(run["faults"]) if f["kind"] == "leave" and f["robot"] == p.robot)
            run["pending"].append((time.monotonic() + self.rng.uniform(1, 3), "agent", p.robot, fault))
            return
        over = run["procs"]["coordinator"].poll() == 0 or run["procs"]["world"].poll() == 0
        if p.kind == "agent" and p.rejoiner and s == 1 and over:
            log = p.log.read_text(errors="replace")
            if "no world has sent it anything" in log or "nobody answered on" in log:
                self.say(f"    {p.name} came back after the end of the run, and said so")
                return
        if p.kind == "agent" and s == 1 and not over:
            log = p.log.read_text(errors="replace")
            if "there is no link to them" in log:
                # It could not reach an agent whose records it needed (a link
                # zenoh failed to make) and left before its wait stopped the
                # run, as it must; the others adopted its particles. Bring it
                # back again: a new process makes new links.
                self.say(f"    {p.name} had no link to an agent it needed and left, saying so: back again")
                fault = {"kind": "no-link", "robot": p.robot, "survived": True}
                run["pending"].append((time.monotonic() + self.rng.uniform(1, 3), "agent", p.robot, fault))
                run["no_link"] = run.get("no_link", 0) + 1
                return
            if p.rejoiner and "no world has sent it anything" in log:
                # No world took it back within its patience while the run went
                # on: the world could not link to this new process (zenoh's
                # "Unable to connect to any locator of scouted peer"), and it
                # gave up, saying so; its particles stayed with their holders.
                # Bring it back again, as above (if the run just ended, the new
                # process finds nothing to rejoin and says so).
                self.say(f"    {p.name} was never taken back by the world (no link?) and left, "
                         "saying so: back again")
                fault = {"kind": "no-link", "robot": p.robot, "survived": True}
                run["pending"].append((time.monotonic() + self.rng.uniform(1, 3), "agent", p.robot, fault))
                run["no_link"] = run.get("no_link", 0) + 1
                return
        if s != 0:
            self.fail(run, f"run {run['index']}: {p.name} ended with {what} (no fault asked for it); "
                           f"log {p.log}")

    def check(self, run):
        """The run's invariants, from its summary.json."""
        a = self.a
        k = run["index"]
        summary = run["out"] / "summary.json"
        if not summary.exists():
            stalled = run["out"] / "stalled.json"
            why = stalled.read_text() if stalled.exists() else "no summary.json"
            self.fail(run, f"run {k}: no summary.json ({why.strip()[:300]})")
            run["outcome"] = "no summary"
            return
        z = json.loads(summary.read_text())
        if z.get("outcome") == "stalled":
            self.fail(run, f"run {k}: stalled after {z['iterations_completed']} iteration(s): {z['error'][:300]}")
            run["outcome"] = "stalled"
            return
        held = sorted(p for ps in z["holders"].values() for p in ps)
        if held != list(range(a.population)):
            self.fail(run, f"run {k}: particles held {held}, not 0..{a.population - 1} each once")
        base = a.population * a.iterations * 2  # limited-time.toml: Nre 1
        rejoins = [m for m in z["membership"] if m["event"] in ("rejoin", "join")]
        # Every rejoin's list is exact (`particles_from`: its final report, or
        # the reports that flag each personal best re-evaluated as handed back;
        # one that never reported re-evaluated nothing that counts).
        handed = sum(len(m["particles"]) for m in rejoins)
        block = math.ceil(a.population / a.robots)
        if run["attached"]:
            # A re-attached coordinator may not hear of a rejoin from before it
            # came (its reports tell it only of a process that reported): each
            # rejoin hands back at most one robot's block.
            if not base <= z["evaluations"] <= base + run["rejoins"] * block:
                self.fail(run, f"run {k}: {z['evaluations']} evaluations, not in "
                               f"[{base}, {base + run['rejoins'] * block}]")
        elif z["evaluations"] != base + handed:
            self.fail(run, f"run {k}: {z['evaluations']} evaluations, not {base} + {handed} "
                           f"re-evaluations of particles handed back")
        # What the soak causes: agents lost (and rejoined), the world back, a
        # coordinator re-attached. `world_lost` and `particles_lost` never are.
        caused = {"agent_lost", "world_back", "reattached"}
        for f in z["faults"]:
            if f["kind"] not in caused:
                self.fail(run, f"run {k}: a fault the soak did not cause: {f}")
        if not math.isfinite(z["final_fitness_mean"]):
            self.fail(run, f"run {k}: final fitness {z['final_fitness_mean']}")
        run["summary"] = {
            "final_fitness_mean": z["final_fitness_mean"],
            "evaluations": z["evaluations"],
            "faults": len(z["faults"]),
            "membership": len(z["membership"]),
            "dropped_messages": z["dropped_messages"],
        }
        run["outcome"] = "ok" if not run["problems"] else "failed"

    def run_one(self, k):
        run = self.start_run(k)
        self.runs.append(run)
        limit = run["t0"] + max(300.0, 20.0 * self.a.iterations * self.a.eval_span)
        next_sample = time.monotonic()
        gave_up = None
        while True:
            now = time.monotonic()
            if now >= next_sample:
                for p in run["all"]:
                    if p.alive():
                        p.sample()
                next_sample = now + 10.0
            over = self.step(run)
            if over:
                break
            if now >= self.next_fault and self.left() > 0 and self.calm(run):
                self.inject(run)
                self.next_fault = time.monotonic() + self.rng.expovariate(1 / self.a.every)
            c = run["procs"]["coordinator"]
            if gave_up is None and c.poll() not in (None, 0) and c.injected is None:
                gave_up = now  # it ended the run (a stall, say): the others go soon
            if gave_up is not None and now > gave_up + 15:
                self.say(f"  the coordinator ended run {k}: stopping what is left of it")
                for p in run["all"]:
                    if p.alive():
                        p.injected = "stall"
                        p.signal(signal.SIGCONT)
                        p.signal(signal.SIGKILL)
                gave_up = float("inf")
            if now > limit:
                self.fail(run, f"run {k}: not over after {limit - run['t0']:.0f} s: a stall")
                for p in run["all"]:
                    if p.alive():
                        p.injected = "stall"
                        p.signal(signal.SIGCONT)
                        p.signal(signal.SIGKILL)
                time.sleep(1)
                for p in run["all"]:
                    p.poll()
                break
            time.sleep(0.1)
        run["wall_s"] = round(time.monotonic() - run["t0"], 1)
        self.check(run)
        self.say(f"run {k}: {run['outcome']} in {run['wall_s']} s, {len(run['faults'])} faults")

    def main(self):
        a = self.a
        core = Path("/proc/sys/kernel/core_pattern").read_text().strip()
        self.say(f"soak: {a.wall:.0f} s, {a.robots} robots, faults {','.join(a.kinds)} every "
                 f"{a.every} s on average, seed {a.seed}, {'plain' if a.plain else 'secured (QUIC)'}; "
                 f"binaries {self.bin}; folder {self.out}; core dumps: {core}")
        interrupted = False
        try:
            k = 0
            while self.left() > 0:
                self.run_one(k)
                k += 1
        except KeyboardInterrupt:
            interrupted = True
            self.say("interrupted")
        finally:
            for p in self.procs:
                if p.poll() is None:
                    p.signal(signal.SIGCONT)
                    p.signal(signal.SIGKILL)
            for c in self.commands:
                if c.poll() is None:
                    c.kill()
        return self.report(interrupted)

    def report(self, interrupted):
        a = self.a
        bound = a.rss_growth_mib * 1024
        kinds = {}
        for p in self.procs:
            kinds.setdefault(p.kind, []).append(p)
        memory = {}
        for kind, ps in kinds.items():
            worst = None
            for p in ps:
                g = p.growth_kib(a.warmup)
                if g is not None and (worst is None or g > worst[0]):
                    worst = (g, p)
                if g is not None and g > bound:
                    self.fail(None, f"{p.name} of {p.log.parent.parent.name}: RSS grew {g / 1024:.1f} MiB "
                                    f"(bound {a.rss_growth_mib} MiB); log {p.log}")
            peak = max((k for p in ps for _, k in p.samples), default=0)
            exits = {}
            for p in ps:
                s = p.status
                key = "running" if s is None else (f"exit {s}" if s >= 0 else signal.Signals(-s).name)
                exits[key] = exits.get(key, 0) + 1
            memory[kind] = {
                "processes": len(ps),
                "exits": exits,
                "peak_rss_mib": round(peak / 1024, 1),
                "largest_growth_mib": None if worst is None else round(worst[0] / 1024, 1),
                "largest_growth_of": None if worst is None else str(worst[1].log),
            }
        ok_runs = sum(1 for r in self.runs if r["outcome"] == "ok")
        lines = []
        lines.append(f"soak of {time.monotonic() - self.t0:.0f} s in {self.out}")
        lines.append(f"runs: {len(self.runs)}, completed with every invariant: {ok_runs}")
        lines.append("")
        lines.append(f"{'run':>4} {'outcome':<11} {'wall s':>7} {'faults':>6} {'rejoins':>7} "
                     f"{'evals':>6} {'final fitness':>13}  logs")
        for r in self.runs:
            s = r.get("summary", {})
            fit = s.get("final_fitness_mean")
            lines.append(f"{r['index']:>4} {r['outcome'] or '-':<11} {r['wall_s'] or 0:>7} "
                         f"{len(r['faults']):>6} {r['rejoins']:>7} {s.get('evaluations', '-'):>6} "
                         f"{'-' if fit is None else f'{fit:.4f}':>13}  {r['folder']}/logs/")
        lines.append("")
        lines.append(f"{'fault':<17} {'injected':>8} {'survived':>8}")
        for k, v in self.faults.items():
            if v["injected"]:
                lines.append(f"{k:<17} {v['injected']:>8} {v['survived']:>8}")
        lines.append("")
        lines.append(f"{'process':<12} {'count':>5} {'peak RSS MiB':>12} {'largest growth MiB':>18}  exits")
        for kind, m in memory.items():
            g = m["largest_growth_mib"]
            exits = ", ".join(f"{k}: {v}" for k, v in sorted(m["exits"].items()))
            lines.append(f"{kind:<12} {m['processes']:>5} {m['peak_rss_mib']:>12} "
                         f"{'-' if g is None else g:>18}  {exits}")
        crashes = [f for f in self.failures if "crashed" in f or "core dump" in f]
        lines.append("")
        lines.append(f"crashes: {len(crashes)}; failures: {len(self.failures)}")
        for f in self.failures:
            lines.append(f"  {f}")
        text = "\n".join(lines)
        print("\n" + text, flush=True)
        (self.out / "soak.txt").write_text(text + "\n")
        record = {
            "wall_s": round(time.monotonic() - self.t0, 1),
            "robots": a.robots,
            "secure": not a.plain,
            "seed": a.seed,
            "runs": [
                {k: (str(v) if isinstance(v, Path) else v) for k, v in r.items()
                 if k not in ("procs", "all", "pending")} for r in self.runs
            ],
            "faults": self.faults,
            "processes": memory,
            "rss_growth_bound_mib": a.rss_growth_mib,
            "crashes": len(crashes),
            "failures": self.failures,
        }
        (self.out / "soak.json").write_text(json.dumps(record, indent=2) + "\n")
        if interrupted:
            return 130
        if not self.runs:
            print("soak: no run completed", file=sys.stderr)
            return 1
        return 1 if self.failures else 0


def terminated(signum, frame):
    raise KeyboardInterrupt  # the soak's processes are killed on the way out


if __name__ == "__main__":
    signal.signal(signal.SIGTERM, terminated)
    sys.exit(Soak(parse_args()).main())
