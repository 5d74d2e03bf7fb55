"""The fixed-rate loop: task table validation, measured rates, simulated time, wall-clock pacing."""

from __future__ import annotations

import pytest

from autopilot.scheduler import (Histogram, IdleCollector, LockstepClock, Scheduler, SchedulerConfigError, Task,
                                 WallClock)
from conftest import FakeWall


def counting(name, rate, log):
    return Task(name, rate, lambda t: log.append((name, t)))


def test_rates_must_divide_the_base_rate():
    with pytest.raises(SchedulerConfigError, match=r"task 'telemetry': rate 30 Hz does not divide the loop rate of 50 Hz"):
        Scheduler(50, [Task("telemetry", 30, lambda t: None)])
    with pytest.raises(SchedulerConfigError, match="positive integer"):
        Scheduler(0, [])
    with pytest.raises(SchedulerConfigError, match="duplicate"):
        Scheduler(50, [Task("a", 50, lambda t: None), Task("a", 10, lambda t: None)])


def test_measured_rates_match_the_table():
    log = []
    table = [counting("control", 50, log), counting("esc", 10, log), counting("status", 1, log),
             counting("slow", 0.5, log), counting("odd", 12.5, log)]
    s = Scheduler(50, table)
    s.run(until_s=10.0)
    counts = {name: sum(1 for n, _ in log if n == name) for name, _ in [(t.name, 0) for t in table]}
    assert counts == {"control": 500, "esc": 100, "status": 10, "slow": 5, "odd": 125}
    assert s.stats()["esc"]["runs"] == 100
    # tasks run in table order within a tick, at the tick's time
    first_tick = [n for n, t in log if t == 0.0]
    assert first_tick == ["control", "esc", "status", "slow", "odd"]


def test_simulated_time_comes_from_the_tick_count():
    """After 24 h at 400 Hz the time is exact: no accumulated floating-point drift."""
    s = Scheduler(400, [])
    s.tick = 24 * 3600 * 400
    assert s.now_s == 86400.0
    assert s.time_us == 86_400_000_000


def test_wall_clock_paces_ticks_with_speedup():
    wall = FakeWall()
    s = Scheduler(50, [Task("work", 50, lambda t: setattr(wall, "t", wall.t + 0.001))],
                  WallClock(speedup=2.0, sleep=wall.sleep, now=wall.now))
    s.run(ticks=100)
    # 100 ticks at 50 Hz is 2 s simulated; at 2x that is 0.99 s of wall time to the last tick start
    assert wall.t == pytest.approx(1000.0 + 99 * 0.01 + 0.001)
    assert s.late_ticks == 0
    assert all(d == pytest.approx(0.009) for d in wall.sleeps[1:])
    assert s.tick_period_error.max < 1e-9


def test_an_overrun_is_counted_and_the_loop_catches_up_without_a_burst():
    wall = FakeWall()
    slow_at = {10}

    def work(t):
        tick = round(t * 50)
        wall.t += 0.1 if tick in slow_at else 0.001  # one tick takes five periods

    s = Scheduler(50, [Task("work", 50, work, budget_s=0.015)], WallClock(1.0, sleep=wall.sleep, now=wall.now))
    starts = []
    orig = s.step

    def step():
        orig()
        starts.append(wall.t)

    s.step = step
    s.run(ticks=30)
    assert s.stats()["work"]["overruns"] == 1  # over its 15 ms budget
    assert s.late_ticks == 1  # tick 11 started more than a period late: re-anchored, not rushed
    gaps = [b - a for a, b in zip(starts[11:], starts[12:])]
    assert min(gaps) == pytest.approx(0.02, abs=1e-9)  # no burst of back-to-back ticks


def test_stop_request_ends_the_run():
    holder = {}

    def stopper(t):
        if t >= 1.0:
            holder["s"].request_stop()

    s = holder["s"] = Scheduler(50, [Task("stopper", 50, stopper)])
    s.run()
    assert s.now_s == pytest.approx(1.02)  # the tick at 1.00 s ran, then the loop stopped


def test_histogram_percentiles():
    h = Histogram()
    for i in range(1, 1001):
        h.record(i * 1e-6)  # 1 µs .. 1 ms
    assert h.percentile(50) == pytest.approx(500e-6, rel=0.02)
    assert h.percentile(99) == pytest.approx(990e-6, rel=0.02)
    assert h.max == pytest.approx(1e-3)
    assert h.n == 1000
    assert Histogram().percentile(99) == 0.0


def test_lockstep_clock_never_waits():
    assert LockstepClock().wait_for(1e9, 0.02) is True
    with pytest.raises(SchedulerConfigError, match="speedup"):
        WallClock(speedup=0)


def test_a_follower_runs_on_its_leaders_pacing():
    """A fleet's vehicles: each scheduler stepped from a task of the leader's. The leader waits;
    a follower never does, counts a tick late when the leader's was, judges budgets in the
    leader's paced time, and keeps its own simulated time at its own rate."""
    from autopilot.scheduler import FollowerClock

    wall = FakeWall()
    slow_at = {10}

    def work(t):
        wall.t += 0.1 if round(t * 50) in slow_at else 0.001

    leader = Scheduler(100, [], WallClock(2.0, sleep=wall.sleep, now=wall.now))
    a = Scheduler(50, [Task("control", 50, work, budget_s=0.015)], FollowerClock(leader))
    b = Scheduler(100, [Task("nothing", 100, lambda t: None)], FollowerClock(leader))
    assert a.clock.paced and a.clock.speedup == 2.0
    leader.add(Task("a", 50, lambda t: a.step()))
    leader.add(Task("b", 100, lambda t: b.step()))
    sleeps_before = len(wall.sleeps)
    leader.run(ticks=60)
    assert a.tick == 30 and b.tick == 60 and a.now_s == b.now_s == pytest.approx(0.6) == leader.now_s
    assert leader.late_ticks == 1  # the slow tick made the leader's next one late
    assert a.late_ticks == b.late_ticks == 1  # each follower counts it
    assert a.stats()["control"]["overruns"] == 1  # 100 ms of wall time against 15 ms / 2
    assert len(wall.sleeps) - sleeps_before <= 60  # only the leader sleeps, at most once a tick
    # a follower of a lockstep leader is not paced: no budgets, no lateness
    lock = Scheduler(50, [], LockstepClock())
    c = Scheduler(50, [Task("control", 50, lambda t: None, budget_s=1e-12)], FollowerClock(lock))
    lock.add(Task("c", 50, lambda t: c.step()))
    lock.run(ticks=10)
    assert not c.clock.paced and c.overruns == 0 and c.tick == 10
# ---- the garbage collector between ticks (IdleCollector) -------------------------------------

class Cycle:
    def __init__(self):
        self.me = self  # a reference cycle: only the cyclic collector frees it


def collections_inside_tasks(run):
    """Run `run(in_task)` with gc.callbacks watching: how many collections started while a task
    was running (in_task[0] True), and how many in all."""
    import gc

    seen = {"inside": 0, "all": 0}
    in_task = [False]

    def watch(phase, info):
        if phase == "start":
            seen["all"] += 1
            seen["inside"] += in_task[0]

    gc.callbacks.append(watch)
    try:
        run(in_task)
    finally:
        gc.callbacks.remove(watch)
    return seen


def test_a_paced_run_collects_garbage_between_ticks_never_inside_a_task():
    """Regression: a generation-2 collection of 13.5 ms ran inside the control task of a default
    `auvemu run` and overran its 10 ms budget. A task that makes cyclic garbage on every tick: the
    garbage is collected, every collection between ticks, and the collector is as it was after."""
    import gc
    import weakref

    wall = FakeWall()
    refs = []
    state = {}

    def run(in_task):
        def work(t):
            in_task[0] = True
            state.setdefault("enabled_in_task", set()).add(gc.isenabled())
            for _ in range(300):
                refs.append(weakref.ref(Cycle()))
            wall.t += 0.001
            in_task[0] = False

        s = Scheduler(50, [Task("control", 50, work)], WallClock(10.0, sleep=wall.sleep, now=wall.now))
        s.run(ticks=200)  # 60 000 cyclic objects, far over the 700-object generation-0 threshold
        state["collector"] = s.collector

    was_enabled = gc.isenabled()
    seen = collections_inside_tasks(run)
    c = state["collector"]
    assert seen["inside"] == 0
    assert sum(c.collections) >= 60 and seen["all"] == sum(c.collections) + 1  # + the one before the first tick
    assert state["enabled_in_task"] == {False}  # no automatic collection while the run is paced
    assert sum(r() is not None for r in refs) < 2000  # collected as the run went, not at the end
    assert gc.isenabled() == was_enabled and gc.get_freeze_count() == 0
    assert c.forced == 0 and c.deferred == 0  # the fake wall clock makes every collection free


def test_a_lockstep_run_leaves_the_collector_alone():
    import gc

    seen_enabled = set()
    s = Scheduler(50, [Task("t", 50, lambda t: seen_enabled.add(gc.isenabled()))])
    s.run(ticks=10)
    assert seen_enabled == {gc.isenabled()} and gc.get_freeze_count() == 0
    assert s.collector.collections == [0, 0, 0] and s.collector.startup_s == 0.0


class FakeGc:
    """gc.get_count / get_threshold / collect for IdleCollector, on a fake wall clock: collecting
    generation g takes cost[g] seconds and resets the counts as CPython does."""

    def __init__(self, wall, cost):
        self.wall, self.cost = wall, cost
        self.count = [0, 0, 0]
        self.log = []

    def counts(self):
        return tuple(self.count)

    def thresholds(self):
        return (700, 10, 10)

    def collect(self, gen):
        self.log.append(gen)
        self.wall.t += self.cost[gen]
        for g in range(gen + 1):
            self.count[g] = 0
        if gen < 2:
            self.count[gen + 1] += 1
        return 0


def test_a_collection_runs_only_in_slack_it_fits_and_the_oldest_due_that_fits():
    wall = FakeWall()
    fake = FakeGc(wall, cost=[0.0002, 0.002, 0.008])
    c = IdleCollector(wall.now, collect=fake.collect, counts=fake.counts, thresholds=fake.thresholds)
    c.idle(0.05)
    assert fake.log == []  # nothing due
    fake.count = [700, 10, 10]  # generation 2 is due
    c.idle(0.05)  # its cost is not known yet: tried, and measured
    assert fake.log == [2] and c.cost_s[2] == pytest.approx(0.008)
    fake.count = [700, 10, 10]
    c.idle(0.010)  # 2 × 8 ms + margin does not fit in 10 ms; nothing else has been measured yet
    assert fake.log == [2, 1]
    fake.count = [700, 10, 10]
    c.idle(0.003)  # neither 2 nor 1 (2 × 2 ms) fits; generation 0's cost is still unknown
    assert fake.log == [2, 1, 0] and c.deferred == 0
    fake.count = [700, 10, 10]
    c.idle(0.0002)  # nothing fits: deferred
    assert fake.log == [2, 1, 0] and c.deferred == 1 and c.forced == 0
    assert c.collections == [1, 1, 1] and c.max_s == pytest.approx([0.0002, 0.002, 0.008])
    # a cost measured once decays each time the generation is measured again
    fake.cost[2] = 0.001
    fake.count = [700, 0, 10]
    c.idle(0.05)
    assert c.cost_s[2] == pytest.approx(0.006)


def test_with_no_slack_garbage_is_still_collected_within_bounds():
    """A loop with no idle time at all (it cannot keep up) still collects: young objects at four
    times the threshold, generation 2 at four times its threshold overdue; both counted as forced."""
    wall = FakeWall()
    fake = FakeGc(wall, cost=[0.001, 0.002, 0.004])
    c = IdleCollector(wall.now, collect=fake.collect, counts=fake.counts, thresholds=fake.thresholds)
    c.cost_s = [0.001, 0.002, 0.004]
    fake.count = [2799, 0, 0]
    c.idle(0.0)
    assert fake.log == [] and c.deferred == 1
    fake.count = [2800, 0, 0]
    c.idle(0.0)
    assert fake.log == [0] and c.forced == 1
    fake.count = [2800, 10, 40]
    c.idle(0.0)
    assert fake.log == [0, 2] and c.forced == 2


def test_a_paced_run_resumed_collects_everything_only_once():
    wall = FakeWall()
    fake = FakeGc(wall, cost=[0.0, 0.0, 0.0])
    c = IdleCollector(wall.now, collect=fake.collect, counts=fake.counts, thresholds=fake.thresholds)
    s = Scheduler(50, [Task("t", 50, lambda t: None)], WallClock(1.0, sleep=wall.sleep, now=wall.now), collector=c)
    s.run(ticks=5)
    s.run(ticks=5)
    assert fake.log == [2]  # the full collection before the first tick
    assert not c.active


def test_a_loop_with_no_slack_still_collects_its_garbage():
    """At 20× a task taking the whole 1 ms period leaves no idle time: collections are forced
    between ticks all the same, so memory stays bounded."""
    import gc
    import weakref

    wall = FakeWall()
    refs = []

    def work(t):
        for _ in range(300):
            refs.append(weakref.ref(Cycle()))
        wall.t += 0.001

    s = Scheduler(50, [Task("control", 50, work)], WallClock(20.0, sleep=wall.sleep, now=wall.now))
    s.run(ticks=200)
    assert s.collector.forced > 0 and s.collector.deferred > 0
    alive = sum(r() is not None for r in refs)
    assert alive <= 4 * gc.get_threshold()[0] + 300
    assert gc.get_freeze_count() == 0


def test_the_worst_tick_is_recorded_with_when_it_happened():
    """`auvemu bench --report` and `auvemu run` report the worst tick of a run, not only p99."""
    wall = FakeWall()

    def work(t):
        wall.t += 0.015 if round(t * 50) == 10 else 0.001  # the tick at 0.2 s takes 15 ms

    s = Scheduler(50, [Task("control", 50, work, budget_s=0.01)], WallClock(1.0, sleep=wall.sleep, now=wall.now))
    s.run(ticks=30)
    r = s.realtime_summary()
    assert r["longest_tick_ms"] == pytest.approx(15.0) and r["longest_tick_at_s"] == pytest.approx(0.2)
    assert r["worst_start_error_ms"] == pytest.approx(0.0, abs=1e-6)  # 15 ms fits the 20 ms period: on time
    assert r["overruns"] == 1 and r["late_ticks"] == 0
    assert r["budgets"] == {"control": {"max_ms": pytest.approx(15.0), "budget_ms": 10.0, "overruns": 1}}
    assert r["ticks"] == 30 and r["period_ms"] == 20.0
    lock = Scheduler(50, [Task("control", 50, work)])
    lock.run(ticks=30)
    assert lock.realtime_summary()["longest_tick_at_s"] is None  # lockstep has no deadlines to report
