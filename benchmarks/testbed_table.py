"""Testbed in the loop (issue 16): the degradation table, the lock-step identity, and what the link costs.

    python benchmarks/testbed_table.py                    # 20 seeds, results/testbed/
    python benchmarks/testbed_table.py --seeds 5 --out results/testbed5

Case 1 as ``python -m swarmsim.run`` runs it (arena 20, 4 swarms of 8, divide-and-conquer,
20 targets, time limit 50), seeds 0..N-1, under each condition:

* in process, no testbed (``python -m swarmsim.run --seed K``);
* through the controller node, lock-step, ideal profile (``--controller remote``): each
  summary is compared with the in-process per-step run's, apart from wall_seconds;
* the vehicles alone, no testbed (``--vehicle microcar``, ``--vehicle microcar_gen1``), to
  tell what the vehicle costs from what the tracker and the radio cost;
* each profile in process (``--testbed amlt-gen2``, ``--testbed amlt-gen1``);
* amlt-gen1 through the node, lock-step: compared with the in-process amlt-gen1 run.

Then, on loopback: the lock-step tick's round trip (frame, readings and clock out, the command
back, the node's controller step included), the node's controller step alone (the same
station in process), a raw Zenoh round trip and one-way throughput of 1.4 kB frames between
this process and an echo process, the node's start-up, and the wall time per trial in
process (compiled loop and per-step loop) and through the node.

Prints markdown (written to OUT/testbed.md) and writes OUT/trials.csv. Everything runs in
this process, one trial at a time, so the timings mean something only on an otherwise idle
machine.
"""

from __future__ import annotations

import csv
import json
import math
import platform
import queue
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from swarmsim.config import with_overrides
from swarmsim.loop.simulation import Simulation
from swarmsim.scenarios import SCENARIOS
from swarmsim.sweeps.stats import mean_ci
from swarmsim.sweeps.files import folder_problem, output_folder_arg, output_problem
from swarmsim.testbed.link import LocalClient, TestbedLink
from swarmsim.testbed.remote import NodeProcess, RemoteClient, free_port
from swarmsim.sweeps.runner import progress_bar
from swarmsim.ui.run import summary_dict
from swarmsim.schema import OneLineParser, count_arg

METRICS = (("avg_time", "avg time", 2, ""), ("time_per_registration", "time per reg.", 2, ""),
           ("avg_error", "avg error", 3, ""), ("false_register_pct", "false reg.", 2, "%"),
           ("true_found", "true targets found", 1, ""))
#: (label, config overrides, through the node, compared with the in-process run of this label).
CONDITIONS = (
    ("in process, no testbed", {}, False, None),
    ("node, lock-step, ideal", {}, True, "in process, no testbed"),
    ("microcar, no testbed", {"vehicle": "microcar"}, False, None),
    ("amlt-gen2 (microcar, in process)", {"vehicle": "microcar", "testbed": {"profile": "amlt-gen2"}}, False, None),
    ("microcar_gen1, no testbed", {"vehicle": "microcar_gen1"}, False, None),
    ("amlt-gen1 (microcar_gen1, in process)", {"vehicle": "microcar_gen1", "testbed": {"profile": "amlt-gen1"}},
     False, None),
    ("amlt-gen1, node, lock-step", {"vehicle": "microcar_gen1", "testbed": {"profile": "amlt-gen1"}}, True,
     "amlt-gen1 (microcar_gen1, in process)"),
)

ECHO = r"""
import sys, zenoh
from controllers.node.transport import session_config
s = zenoh.open(session_config("peer", listen=(sys.argv[1],)))
pub = s.declare_publisher("bench/back")
count = [0]
def on(sample):
    data = bytes(sample.payload)
    if data[:1] == b"E":
        pub.put(data)
    elif data[:1] == b"D":
        pub.put(b"D" + str(count[0]).encode())
        count[0] = 0
    else:
        count[0] += 1
sub = s.declare_subscriber("bench/out", on)
print("ready", flush=True)
sys.stdin.read()
s.close()
"""


def comparable(result, cfg) -> dict:
    summary = summary_dict(result, cfg)
    summary.pop("wall_seconds")
    return json.loads(json.dumps(summary))


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import os
    from importlib.metadata import version

    import mujoco

    return (f"{os.cpu_count()} cores, {cpu}; Python {platform.python_version()}, MuJoCo {mujoco.__version__}, "
            f"numpy {np.__version__}, eclipse-zenoh {version('eclipse-zenoh')}")


class TimedClient:
    """Wraps a station client's tick with a wall-clock timer."""

    def __init__(self, client):
        self.client, self.times = client, []

    def __getattr__(self, name):
        return getattr(self.client, name)

    def tick(self, *args, **kwargs):
        start = time.perf_counter()
        try:
            return self.client.tick(*args, **kwargs)
        finally:
            self.times.append(time.perf_counter() - start)


def run_condition(base, overrides, seed, node_endpoint=None, tick_times=None):
    cfg = with_overrides(base, overrides) if overrides else base
    if node_endpoint is None:
        start = time.perf_counter()
        result = Simulation(cfg, seed).run()
        return cfg, result, time.perf_counter() - start
    client = TimedClient(RemoteClient(endpoint=node_endpoint))
    link = TestbedLink(client)
    try:
        start = time.perf_counter()
        result = Simulation(cfg, seed, controller=link).run()
        wall = time.perf_counter() - start
    finally:
        link.close()
    if tick_times is not None:
        tick_times.extend(client.times)
    return cfg, result, wall


def raw_transport(n_round_trips: int = 2000, n_frames: int = 20000, size: int = 1420) -> dict:
    """Round trip and one-way throughput between this process (client) and an echo process (peer)."""
    import zenoh

    from controllers.node.transport import session_config

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    echo = subprocess.Popen([sys.executable, "-c", ECHO, endpoint], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            text=True)
    try:
        assert echo.stdout.readline().startswith("ready")
        s = zenoh.open(session_config("client", connect=(endpoint,)))
        inbox: queue.Queue = queue.Queue()
        sub = s.declare_subscriber("bench/back", lambda sample: inbox.put(bytes(sample.payload)))
        pub = s.declare_publisher("bench/out")
        time.sleep(0.5)
        payload = b"E" + bytes(size - 1)
        rtt = []
        for _ in range(n_round_trips):
            start = time.perf_counter()
            pub.put(payload)
            inbox.get(timeout=5)
            rtt.append(time.perf_counter() - start)
        frame = b"F" + bytes(size - 1)
        start = time.perf_counter()
        for _ in range(n_frames):
            pub.put(frame)
        pub.put(b"D")
        got = inbox.get(timeout=60)
        wall = time.perf_counter() - start
        sub.undeclare()
        s.close()
    finally:
        echo.stdin.close()
        echo.wait(10)
    received = int(got[1:])
    return {"rtt_median_us": 1e6 * float(np.median(rtt)), "rtt_p95_us": 1e6 * float(np.percentile(rtt, 95)),
            "frames_per_s": received / wall, "mb_per_s": received * size / wall / 1e6, "received": received,
            "sent": n_frames, "size": size}


def station_step_cost(base, seed: int) -> list[float]:
    """Wall time of the ideal station's tick in process (the controller step the node runs per tick)."""
    sim = Simulation(base, seed)
    client = TimedClient(LocalClient(sim.controller))
    sim.controller = TestbedLink(client).bind(sim)
    sim.run()
    return client.times


def cell(values, decimals, unit) -> str:
    mean, half, n = mean_ci(values)
    if not math.isfinite(mean):
        return "n/a"
    return f"{mean:.{decimals}f}{unit}" + (f" ± {half:.{decimals}f}{unit}" if math.isfinite(half) else "")


def main(argv=None) -> str:
    p = OneLineParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=count_arg(2, 100_000, " (a confidence interval needs two)"), default=20,
                   help="seeds 0..N-1 per condition, at most 100000 (default 20)")
    p.add_argument("--out", type=lambda t: Path(output_folder_arg(t)), default=Path("results/testbed"), help="output folder")
    args = p.parse_args(argv)
    problem = folder_problem(args.out) or output_problem(args.out / "testbed.md") or \
        output_problem(args.out / "trials.csv")
    if problem is not None:  # found now, not in a traceback after every run
        p.error(f"argument --out: {problem}; allowed: a folder where testbed.md and trials.csv can be written")
    args.out.mkdir(parents=True, exist_ok=True)
    base = SCENARIOS["case1"]()
    seeds = range(args.seeds)
    started = time.perf_counter()

    node = NodeProcess()
    t0 = time.perf_counter()
    endpoint = node.start()
    node_start = time.perf_counter() - t0
    rows, records, identical, tick_times = {}, [], {}, []
    per_step_wall, reference = [], {}
    bar = progress_bar(len(CONDITIONS) * len(seeds), "testbed_table", unit="run")
    try:
        for label, overrides, remote, compare_to in CONDITIONS:
            rows[label] = []
            for seed in seeds:
                cfg, result, wall = run_condition(base, overrides, seed, endpoint if remote else None,
                                                  tick_times if label == "node, lock-step, ideal" else None)
                m = result.metrics
                values = {"avg_time": m.avg_time, "time_per_registration": m.time_per_registration,
                          "avg_error": m.avg_error, "false_register_pct": m.false_register_pct,
                          "true_found": m.true_found, "registered": m.registered, "wall_s": wall}
                rows[label].append(values)
                records.append({"condition": label, "seed": seed, **values})
                bar.update()
                if not remote:
                    reference[(label, seed)] = comparable(result, cfg)
                if compare_to is not None:
                    if compare_to == "in process, no testbed":  # the identity is with the per-step loop
                        start = time.perf_counter()
                        ref = comparable(Simulation(cfg, seed).run(), cfg)
                        per_step_wall.append(time.perf_counter() - start)
                    else:
                        ref = reference[(compare_to, seed)]
                    identical.setdefault(label, []).append(comparable(result, cfg) == ref)
            bar.write(f"{label}: done ({time.perf_counter() - started:.0f} s)", file=sys.stderr)
    finally:
        bar.close()
        node.stop()
    station = station_step_cost(base, 0)
    raw = raw_transport()

    n = args.seeds
    lines = [f"Case 1 (arena 20, 4 swarms of 8, divide-and-conquer, 20 targets, time limit 50), seeds 0-{n - 1}: "
             "mean ± 95% CI half-width (Student t) over the seeds. `python benchmarks/testbed_table.py`"
             + (f" `--seeds {n}`" if n != 20 else "") + f"; {machine()}.", "",
             "| condition | " + " | ".join(m[1] for m in METRICS) + " | same summary as in process |",
             "|---|" + "---:|" * len(METRICS) + "---|"]
    for label, _, _, compare_to in CONDITIONS:
        cells = [cell([r[m] for r in rows[label]], d, u) for m, _, d, u in METRICS]
        same = f"{sum(identical[label])}/{len(identical[label])}" if label in identical else ""
        lines.append(f"| {label} | " + " | ".join(cells) + f" | {same} |")
    med = lambda xs, q=50: 1e3 * float(np.percentile(xs, q))  # noqa: E731 (ms)
    walls = {label: [r["wall_s"] for r in rows[label]] for label in rows}
    ticks = len(tick_times) / n
    lines += ["", "| on loopback | median | p95 |", "|---|---:|---:|",
              f"| lock-step tick round trip (3 messages out, command back, node's controller step included), ms | "
              f"{med(tick_times):.3f} | {med(tick_times, 95):.3f} |",
              f"| the same station's tick in process (the node's share), ms | {med(station):.3f} | "
              f"{med(station, 95):.3f} |",
              f"| raw Zenoh round trip, {raw['size']} B each way, separate processes, µs | {raw['rtt_median_us']:.0f} | "
              f"{raw['rtt_p95_us']:.0f} |",
              "", "| cost | value |", "|---|---:|",
              f"| one-way throughput, {raw['size']} B frames, client -> peer | {raw['frames_per_s']:,.0f} frames/s "
              f"({raw['mb_per_s']:.0f} MB/s; {raw['received']} of {raw['sent']} received) |",
              f"| lock-step ticks per second through the node | {1.0 / float(np.median(tick_times)):,.0f} |",
              f"| trial in process, compiled loop (median of {n}) | {np.median(walls['in process, no testbed']):.3f} s |",
              f"| trial in process, per-step loop (median of {len(per_step_wall)}) | {np.median(per_step_wall):.3f} s |",
              f"| trial through the node, lock-step, ideal (median of {n}; {ticks:.0f} ticks; configure included) | "
              f"{np.median(walls['node, lock-step, ideal']):.3f} s |",
              f"| trial amlt-gen1 in process / through the node (medians) | "
              f"{np.median(walls['amlt-gen1 (microcar_gen1, in process)']):.3f} s / "
              f"{np.median(walls['amlt-gen1, node, lock-step']):.3f} s |",
              f"| node start-up (import, kernels from numba's cache, listen) | {node_start:.2f} s |"]
    text = "\n".join(lines) + "\n"
    (args.out / "testbed.md").write_text(text)
    with open(args.out / "trials.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(records[0]))
        writer.writeheader()
        writer.writerows(records)
    print(text)
    print(f"{time.perf_counter() - started:.0f} s wall; {args.out / 'testbed.md'}", file=sys.stderr)
    return text


if __name__ == "__main__":
    from _cli import run  # benchmarks/_cli.py: one line and 130 / 143 on a signal

    run(main)
