"""The client attached to a running realtime fleet: truth frames with the right robot count and
poses that agree with the run's trajectory.csv at the same ticks; beacons; run.mcap on the
monotonic clock; the watch table."""

from __future__ import annotations

import json
import subprocess
import sys
import time

from mcap.reader import make_reader

import fleet_client

from conftest import start_fleet


def test_the_client_reads_truth_frames_that_agree_with_the_runs_csv(fleet_bin, run_id, out_dir):
    before_ns = time.monotonic_ns()
    proc = start_fleet(
        fleet_bin,
        ["paper-3", "--mode", "realtime", "--duration", "5", "--run-id", run_id,
         "--out", str(out_dir), "--no-plots"],
    )
    try:
        with fleet_client.attach(run_id, fleet=fleet_bin, timeout=60) as fleet:
            frames, beacons = [], []
            for f in fleet.truth(limit=150, idle_timeout=30):
                frames.append(f)
                beacons.extend(fleet.poll_beacons())
            assert fleet.robots == 3
            assert fleet.rejected == 0
    finally:
        code = proc.wait(timeout=120)
    after_ns = time.monotonic_ns()
    assert code == 0
    assert len(frames) >= 100
    assert all(len(f.robots) == 3 for f in frames)
    ticks = [f.tick for f in frames]
    assert ticks == sorted(ticks) and len(set(ticks)) == len(ticks)
    # Beacons of every robot, each robot's in order.
    assert {b.robot for b in beacons} == {0, 1, 2}
    for i in range(3):
        seqs = [b.seq for b in beacons if b.robot == i]
        assert seqs == sorted(seqs), i

    csv = fleet_client.load(out_dir, source="csv").trajectory
    by_t = {t: g.set_index("robot") for t, g in csv.groupby("t")}
    for f in frames:
        rows = by_t[f.t]
        for r in f.robots:
            row = rows.loc[r.id]
            assert (row.x, row.y, row.theta) == (r.x, r.y, r.theta), (f.tick, r.id)
            assert bool(row.alive) == r.alive

    # In realtime, run.mcap's log times are the host's monotonic clock (the world's publish
    # stamps), the clock this process reads too: increasing, and inside the run.
    with open(out_dir / "run.mcap", "rb") as fh:
        msgs = [(c.topic, m) for _, c, m in make_reader(fh).iter_messages(
            topics=["/scene", "/world/truth"], log_time_order=False)]
    scenes = [m.log_time for topic, m in msgs if topic == "/scene"]
    stamps = [json.loads(m.data)["stamp_ns"] for topic, m in msgs if topic == "/world/truth"]
    assert len(scenes) == len(csv) // 3
    assert scenes == stamps
    assert all(a < b for a, b in zip(scenes, scenes[1:]))
    assert before_ns < scenes[0] and scenes[-1] < after_ns


def test_watch_prints_a_live_table_until_the_run_ends(fleet_bin, run_id, out_dir):
    proc = start_fleet(
        fleet_bin,
        ["paper-3", "--mode", "realtime", "--duration", "2", "--run-id", run_id,
         "--out", str(out_dir), "--no-plots"],
    )
    try:
        w = subprocess.run(
            [sys.executable, "-m", "fleet_client", "watch", run_id, "--fleet", str(fleet_bin)],
            capture_output=True,
            text=True,
            timeout=120,
        )
    finally:
        proc.wait(timeout=120)
    assert w.returncode == 0, w.stderr
    assert "robot" in w.stdout and "alive" in w.stdout
    assert "tick 200" in w.stdout, "the last table is the final state"
