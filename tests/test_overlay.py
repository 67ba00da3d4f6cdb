"""'ballbeam overlay' and the Rerun layer: the .rrd read back holds both sources of every signal, one row
per logged sample, the ghost's transforms; the live streamer; the shadow and closed-loop twins."""

import os
from collections import defaultdict

import numpy as np
import pytest

from ballbeam.tools.cli import main

DURATION_S = 1.5      # short virtual-rig run: 1500 samples at 1 kHz


def _rig_log(spec, path, *, duration_s=DURATION_S, plant="twin"):
    """A run log from the virtual rig (the hardware bridge's loop on the twin behind the board interface)."""
    from ballbeam.control.deadzone import DeadZoneCompensator
    from ballbeam.control.presets import PRESETS, design
    from ballbeam.control.runtime import make_controller
    from ballbeam.hardware.loop import LoopOptions, run_scenario
    from ballbeam.twin.virtual import VirtualBoard
    from ballbeam.twin.scenario import Reference, Scenario

    dt = 1.0 / spec.sampling.control_rate_Hz
    d = design(spec, PRESETS["4.6"], name="4.6")
    comp = DeadZoneCompensator(polarity=spec.motor_friction.polarity)
    ctrl = make_controller(d, dt, spec.motor_voltage_limit_V, deadzone=comp)
    sc = Scenario(duration_s=duration_s, reference=Reference(amplitude=0.15), x0_m=0.05)
    board = VirtualBoard(spec, dt, plant=plant, x0_m=sc.x0_m)
    meta = {"controller": {**d.to_json(), "deadzone_comp": True, "anti_windup": True}, "controller_name": "4.6",
            "scenario": {"duration_s": duration_s, "x0_m": sc.x0_m}}
    res = run_scenario(board, ctrl, spec, sc,
                       options=LoopOptions(log_path=path, meta=meta, realtime=False, handle_signals=False))
    assert res.completed
    return path


@pytest.fixture(scope="module")
def rig_log(tmp_path_factory, spec):
    return _rig_log(spec, tmp_path_factory.mktemp("overlay") / "rig.csv")


@pytest.fixture(scope="module")
def long_log(tmp_path_factory, spec):
    """(meta, data) of a 6 s virtual-rig run, for the offline and the live re-synced shadow (the open
    loop's drift needs the 6 s: over 4 s left alone it is no worse than re-synced)."""
    from ballbeam.models.runlog import read_log
    return read_log(_rig_log(spec, tmp_path_factory.mktemp("overlay") / "long.csv", duration_s=6.0))


def _rows(rrd):
    """{entity path: (time rows, static rows, components)} of an .rrd, read back with rerun.chunk.RrdReader."""
    from rerun.chunk import RrdReader

    rows = defaultdict(lambda: [0, 0, set()])
    for ch in RrdReader(str(rrd)).stream().to_chunks():
        r = rows[str(ch.entity_path).lstrip("/")]
        r[1 if ch.is_static else 0] += ch.num_rows
        r[2].update(ch.to_record_batch().schema.names)
    return rows


def _assert_overlay(rows, n):
    for src in ("rig", "twin"):
        for sig in ("x", "theta", "u"):
            assert rows[f"{src}/{sig}"][0] == n, f"{src}/{sig}: {rows[f'{src}/{sig}'][0]} rows for {n} samples"
            assert "Scalars:scalars" in rows[f"{src}/{sig}"][2]
    for sig in ("x", "theta", "u"):
        assert rows[f"residual/{sig}"][0] == n
    assert rows["reference/x"][0] == n
    for src in ("rig", "twin"):             # the poses: the rig's and the ghost's transforms, one per sample
        for body in ("beam", "ball"):
            r = rows[f"{src}/model/{body}"]
            assert r[0] == n and {"Transform3D:quaternion", "Transform3D:translation"} <= r[2]
    ghost = [p for p in rows if p.startswith("twin/model/beam/") or p.startswith("twin/model/ball/")]
    assert "twin/model/ball/ball" in ghost and "twin/model/beam/channel" in ghost
    assert all(rows[p][1] == 1 and "Mesh3D:vertex_positions" in rows[p][2] for p in ghost)
    assert not any(p.startswith("twin/model/base") for p in rows)          # the ghost has the moving bodies only
    assert "rig/model/base/support_plate" in rows


def test_overlay_shadow_rrd(rig_log, tmp_path, capsys):
    from ballbeam.models.runlog import read_log

    _, data = read_log(rig_log)
    n = data["t"].size
    rrd = tmp_path / "run.rrd"
    assert main(["overlay", str(rig_log), "--save", str(rrd)]) == 0
    out = capsys.readouterr().out
    assert "RMS residual x" in out and "RMS residual theta" in out and str(rrd) in out
    _assert_overlay(_rows(rrd), n)


def test_overlay_closed_loop_json(rig_log, tmp_path, capsys):
    import json

    from ballbeam.models.runlog import read_log

    _, data = read_log(rig_log)
    rrd = tmp_path / "cl.rrd"
    assert main(["overlay", str(rig_log), "--twin", "closed-loop", "--save", str(rrd), "--json"]) == 0
    obj = json.loads(capsys.readouterr().out)
    assert obj["samples"] == data["t"].size and set(obj["rms"]) == {"x", "theta", "u"}
    # the virtual rig is the twin with the safety layer's 1 s soft start: close, not equal
    assert 0 < obj["rms"]["x"] < 0.05 and 0 < obj["rms"]["theta"] < 0.05
    _assert_overlay(_rows(rrd), data["t"].size)


def test_overlay_two_logs_default_path(rig_log, tmp_path, capsys, spec):
    other = _rig_log(spec, tmp_path / "nonlinear.csv", plant="nonlinear")
    assert main(["overlay", str(rig_log), str(other)]) == 0          # headless default: LOG.rrd beside the log
    from ballbeam.models.runlog import read_log

    rows = _rows(rig_log.with_suffix(".rrd"))
    n = read_log(rig_log)[1]["t"].size
    assert rows["rig/x"][0] == n and "Scalars:scalars" in rows["rig/x"][2]      # the rig's run in it, whole
    assert "nonlinear.csv" in capsys.readouterr().out


@pytest.mark.parametrize("content", [None, "", "# ballbeam run log v1\nt,u,x\n0,0,0\n", "t,u,x,theta\n0,0,a,0\n"])
def test_overlay_bad_log_one_line_exit_2(tmp_path, capsys, content):
    p = tmp_path / "broken.csv"
    if content is not None:
        p.write_text(content)
    assert main(["overlay", str(p), "--save", str(tmp_path / "x.rrd")]) == 2
    out, err = capsys.readouterr()
    assert err.count("\n") == 1 and "error" in err
    assert not (tmp_path / "x.rrd").exists()


def test_overlay_spawn_without_display(rig_log, monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["overlay", str(rig_log), "--spawn"]) == 2
    assert "display" in capsys.readouterr().err


def test_shadow_twin_reproduces_the_twin(spec):
    """Fed a twin run's motor voltage without noise, the shadow twin is that run (the twin is deterministic)."""
    from ballbeam.control.presets import PRESETS, design
    from ballbeam.control.runtime import make_controller
    from ballbeam.twin.scenario import Reference, Scenario
    from ballbeam.twin.shadow import shadow_replay
    from ballbeam.twin.sim import Chain, simulate

    dt = 1e-3
    ctrl = make_controller(design(spec, PRESETS["4.6"]), dt, spec.motor_voltage_limit_V)
    run = simulate(spec, ctrl, Scenario(duration_s=0.5, reference=Reference(amplitude=0.1)),
                   chain=Chain(noise=False), seed=0)
    tw = shadow_replay(spec, run.meta, run.data)
    assert np.max(np.abs(tw["x"] - run.data["x_true"])) < 1e-12
    assert np.max(np.abs(tw["theta"] - run.data["theta_true"])) < 1e-12


def test_closed_loop_stepper_is_simulate(spec):
    """ClosedLoopTwin (the live case) does what simulate does, sample for sample, with the same seed."""
    from ballbeam.control.presets import PRESETS, design
    from ballbeam.control.runtime import make_controller
    from ballbeam.twin.scenario import Reference, Scenario
    from ballbeam.twin.shadow import ClosedLoopTwin
    from ballbeam.twin.sim import simulate

    dt = 1e-3
    d = design(spec, PRESETS["4.6"])
    sc = Scenario(duration_s=0.4, reference=Reference(amplitude=0.1), x0_m=0.02)
    run = simulate(spec, make_controller(d, dt, spec.motor_voltage_limit_V), sc, seed=3)
    n = run.data["t"].size
    tw = ClosedLoopTwin(spec, make_controller(d, dt, spec.motor_voltage_limit_V), dt, x0_m=0.02, seed=3,
                        noise_samples=n)
    out = np.array([tw.step(r) for r in run.data["reference"]])
    assert np.array_equal(out[:, 0], run.data["x_true"]) and np.array_equal(out[:, 2], run.data["u"])


LIVE_SAMPLES, LIVE_RATE_HZ = 2000, 100.0


@pytest.fixture(scope="module")
def live_session(spec, tmp_path_factory):
    """One live-streamer session for the two tests below (a process start is seconds of imports): a shadow
    twin saved to an .rrd, the process given every CPU this one may use while this one is held to the first
    of them as it starts the stream, so that the stream's own affinity (all of them) is seen to be set, not
    inherited; and the stream is not starved on one busy CPU (it runs at idle priority). Returns (the CPUs
    given or None, {thread id: (affinity, scheduler)} read while it ran, its statistics, the .rrd)."""
    from ballbeam.twin.rerun_live import LiveStreamer

    rrd = tmp_path_factory.mktemp("live") / "live.rrd"
    mine = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
    cpus = None if mine is None else set(mine) if len(mine) > 1 else {min(mine)}
    s = LiveStreamer(spec, 1e-3, sink="save", save_path=rrd, twins=("shadow",), rate_Hz=LIVE_RATE_HZ, cpus=cpus)
    s.push(0.0, 0.0, 0.0, 0.0, 0.0)          # before start: a no-op
    threads = {}
    if mine is not None and len(mine) > 1:
        os.sched_setaffinity(0, {min(mine)})
    try:
        s.start()
    finally:
        if mine is not None:
            os.sched_setaffinity(0, mine)
    with s:
        if cpus is not None:
            for t in os.listdir(f"/proc/{s._proc.pid}/task"):
                threads[int(t)] = (os.sched_getaffinity(int(t)), os.sched_getscheduler(int(t)))
        n = LIVE_SAMPLES
        for k in range(n):
            s.push(k * 1e-3, 0.001 * k / n, 0.0, 0.5, 0.1)
    return cpus, threads, s.stats, rrd


def test_live_streamer_rrd(live_session):
    """The live streamer logs the rig and the shadow twin, decimated, from a separate process."""
    _, _, st, rrd = live_session
    n, rate = LIVE_SAMPLES, LIVE_RATE_HZ
    assert st["pushed"] == n and st["dropped"] == 0 and st["twin_steps"] == n
    assert st["rms"]["u"] == 0.0 and st["rms"]["x"] > 0        # the shadow twin is fed the rig's voltage
    every = int(round(1.0 / (rate * 1e-3)))
    rows = _rows(rrd)
    m = len(range(0, n, every))
    for p in ("rig/x", "rig/theta", "rig/u", "twin/x", "twin/theta", "twin/u", "residual/x", "reference/x",
              "rig/model/beam", "rig/model/ball", "twin/model/beam", "twin/model/ball"):
        assert rows[p][0] == m, p
    assert rows["twin/model/ball/ball"][1] == 1


def test_resynced_shadow_measures_model_error_not_drift(spec, long_log):
    # the virtual rig is the twin itself: the shadow fed its voltage differs from it only by the
    # unmeasured input noise and the sensors' noise, so put back on the measured state every 0.5 s
    # its gap stays at the noise's size, while left alone the unstable open loop drifts away
    from ballbeam.twin.shadow import shadow_replay

    meta, data = long_log
    rms = {}
    for resync in (0.0, 0.5):
        tw = shadow_replay(spec, meta, data, resync_s=resync)
        rms[resync] = float(np.sqrt(np.mean((data["x"] - tw["x"]) ** 2)))
    assert rms[0.5] < 3e-3                 # a few times the 1 mm sensor noise (rig-facts' assumption)
    assert rms[0.5] < rms[0.0] / 3


def test_trailing_state_is_exact_for_a_constant_acceleration():
    # closed form: x = a + b t + c t^2 has value a + b t1 + c t1^2 and slope b + 2 c t1 at t1;
    # a straight line fitted over the same window would lag by half of it
    from ballbeam.twin.shadow import trailing_state

    t = np.arange(101) * 1e-3 + 2.0
    a, b, c = 0.05, -0.3, 0.8
    th = 0.01 - 0.2 * t
    x, th1, xd, thd = trailing_state(t, a + b * t + c * t ** 2, th)
    t1 = t[-1]
    assert x == pytest.approx(a + b * t1 + c * t1 ** 2, abs=1e-9)
    assert xd == pytest.approx(b + 2 * c * t1, abs=1e-7)
    assert th1 == pytest.approx(0.01 - 0.2 * t1, abs=1e-9) and thd == pytest.approx(-0.2, abs=1e-7)
    with pytest.raises(ValueError):
        trailing_state(t[:2], t[:2], t[:2])


def test_live_resynced_shadow_measures_model_error_not_drift(spec, long_log, tmp_path):
    # the live worker, fed a virtual-rig log in 100-sample chunks as from the ring: re-synced
    # every 0.5 s from a causal fit over 0.3 s, its shadow stays within the sensor noise's size of the rig,
    # as the offline replay's does (test above), and far closer than left alone
    from ballbeam.twin.rerun_worker import _LiveWorker

    meta, data = long_log
    rows = np.column_stack([data["t"], data["x"], data["theta"], data["u"], data["reference"]])
    rms = {}
    for resync in (0.0, 0.5):
        cfg = {"spec": spec, "dt_s": 1e-3, "sink": "save", "save_path": str(tmp_path / f"r{resync}.rrd"),
               "twins": ("shadow",), "controller": None, "x0_m": None, "theta0_rad": None, "rate_Hz": 50.0,
               "capacity": 1 << 16, "poll_s": 0.1, "web_port": None, "grpc_port": None, "seed": 0,
               "resync_s": resync, "rate_window_s": 0.3}
        w = _LiveWorker(cfg)
        for i in range(0, rows.shape[0], 100):
            w.process(rows[i:i + 100])
        w.close()
        assert w.steps == rows.shape[0]
        assert w.resyncs == (len(range(500, rows.shape[0], 500)) if resync else 0)
        rms[resync] = float(np.sqrt(w.sq[0] / w.nres))
    assert rms[0.5] < 3e-3                 # a few times the 1 mm sensor noise (rig-facts' assumption)
    assert rms[0.5] < rms[0.0] / 3


@pytest.mark.skipif(not hasattr(os, "sched_getaffinity"), reason="CPU affinity needs Linux")
def test_live_streamer_runs_on_the_cpus_given(live_session, spec, tmp_path):
    # the stream's process keeps to the CPUs given (the loop's is left out on the rig): every thread,
    # those numpy's import started before the pinning and Rerun's after it
    from ballbeam.twin.rerun_live import LiveStreamer

    cpus, threads, _, _ = live_session
    assert len(threads) > 1 and all(aff == cpus for aff, _ in threads.values())
    # and every thread at the lowest priority, so that a busy machine gives the loop the CPU
    assert all(sched == os.SCHED_IDLE for _, sched in threads.values())
    with pytest.raises(ValueError, match="CPU"):
        LiveStreamer(spec, 1e-3, sink="save", save_path=tmp_path / "d.rrd", cpus=[])


def test_live_worker_steps_the_same_however_its_stepping_is_cut(spec, tmp_path):
    # the stream steps its twins only in the loop's idle time, so a chunk is stepped in pieces cut
    # wherever the window closes; the twins' outputs, the residual sums and the logged rows must
    # not depend on where (one pass over the run is the reference)
    from ballbeam.control.presets import PRESETS, design
    from ballbeam.control.runtime import make_controller
    from ballbeam.models.runlog import read_log
    from ballbeam.twin.rerun_worker import _LiveWorker

    meta, data = read_log(_rig_log(spec, tmp_path / "cut.csv", duration_s=1.2))
    rows = np.column_stack([data["t"], data["x"], data["theta"], data["u"], data["reference"]])
    d = design(spec, PRESETS["4.6"])
    out = {}
    for how in ("whole", "cut"):
        cfg = {"spec": spec, "dt_s": 1e-3, "sink": "save", "save_path": str(tmp_path / f"{how}.rrd"),
               "twins": ("shadow", "closed-loop"), "controller": make_controller(d, 1e-3, spec.motor_voltage_limit_V),
               "x0_m": None, "theta0_rad": None, "rate_Hz": 100.0, "capacity": 1 << 16, "poll_s": 0.2,
               "web_port": None, "grpc_port": None, "seed": 0, "resync_s": 0.25, "rate_window_s": 0.1}
        w = _LiveWorker(cfg)
        # the second twin is named for what it is, not "twin2"
        assert [src for src, _, _ in w.twins] == ["twin", "closed_loop"]
        if how == "whole":
            assert w.advance(rows) == rows.shape[0]
        else:
            rng = np.random.default_rng(1)
            left = rows
            while left.shape[0]:
                budget = iter(range(int(rng.integers(0, 40))))
                m = w.advance(left, may_go=lambda: next(budget, None) is not None)
                left = left[m:]
        pend = w._pending
        out[how] = (np.concatenate([p[0] for p in pend]), [np.concatenate([p[1][i] for p in pend]) for i in (0, 1)],
                    w.sq.copy(), w.resyncs, w.steps)
        w.flush()
        assert w.logged == len(range(0, rows.shape[0], 10))
        w.close()
    a, b = out["whole"], out["cut"]
    np.testing.assert_array_equal(a[0], b[0])
    for i in (0, 1):
        np.testing.assert_array_equal(a[1][i], b[1][i])
    np.testing.assert_allclose(a[2], b[2], rtol=1e-12)
    assert a[3] == b[3] == 4 and a[4] == b[4] == 2 * rows.shape[0]
