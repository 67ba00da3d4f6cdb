"""Wall time of identifying 20 s of 1 kHz closed-loop data, all three methods (target: <= 5 s each).

Data: the MuJoCo twin (ballbeam.twin, full signal chain and noise, motor friction off) under
the project's StateFeedback controller with the Sec. 5.3.1 gains, the thesis' 12 Hz order-8
excitation at 1 V rms; a second run (other excitation and noise seeds) validates. Printed per
method (and the grey box with K/R held at the datasheet value): wall time, the error of A[1,2], A[3,0], A[3,3], B[3] against the twin's own
linearisation (ballbeam.twin.validate), the fit on the fitting run and on the validation run.

``--friction``: the same with the motor's friction on and the Table 6.2 dead-zone compensation
in the controller, as the thesis' experiments ran (for information: the linearisation is the
friction-free model's, and the compensated motor's damping is the friction fit's), and a further
row "grey fric": ``identify --friction`` (K/R held), its fit that of the grey box as fitted
(control/identify/plant.py). Its ceiling on these logs: benchmarks/study_identify_ceiling.py. The
5 s target covers the friction-free methods (the friction fit takes longer, README "Identifying a rig").

``--ball``: ``identify --method ball`` instead, on a lab-like log: the twin under the 4.4.2 controller
tracking a 0.1 m square wave (period 8 s) for 40 s, resampled to a 10 Hz logger's 0.1 s by
``import-log``'s resampling (models/foreign_log.py); printed: wall time, the rolling factor against the
twin's (the spec's), the held-out 10-step prediction fit and any warning.

Run: ``python benchmarks/bench_identify.py [--friction | --ball]`` (from any directory but the repository root).
"""

from __future__ import annotations

import argparse
import sys
import time


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--friction", action="store_true", help="motor friction on, dead-zone compensation on")
    ap.add_argument("--ball", action="store_true", help="the ball row on a 10 Hz import of a tracking run")
    args = ap.parse_args(argv)
    if args.ball:
        return _ball()

    from ballbeam.control.deadzone import DeadZoneCompensator
    from ballbeam.control.excitation import bandlimited_noise
    from ballbeam.control.identify import LoopChain, identify, validate
    from ballbeam.control.presets import preset
    from ballbeam.control.runtime import make_controller
    from ballbeam.models.spec import load_spec
    from ballbeam.twin.scenario import Scenario
    from ballbeam.twin.sim import Chain, simulate
    from ballbeam.twin.validate import linearise

    spec = load_spec()
    d = preset(spec, "5.3.1")
    dt = 1e-3
    comp = DeadZoneCompensator(polarity=spec.motor_friction.polarity) if args.friction else None

    def ctrl():
        return make_controller(d, dt, spec.motor_voltage_limit_V, deadzone=comp)

    def run(seed):
        e = bandlimited_noise(20.0, dt, cutoff_Hz=12.0, order=8, rms_V=1.0, seed=seed)
        return simulate(spec, ctrl(), Scenario(duration_s=20.0, excitation_V=e), plant="twin",
                        chain=Chain(friction=args.friction), seed=10 + seed).data

    lin = linearise(spec)
    ref = {"A[1,2]": lin.A[1, 2], "A[3,0]": lin.A[3, 0], "A[3,3]": lin.A[3, 3], "B[3]": lin.B[3, 0]}
    fit_run, val_run = run(1), run(2)
    chain = LoopChain.from_spec(spec)
    worst = 0.0
    print(f"MuJoCo twin, friction {'on, dead-zone compensation on' if args.friction else 'off'}, "
          f"{len(fit_run['t'])} samples at 1 kHz")
    kr = {"K_over_R_N_m_per_V": spec.motor.torque_constant_N_m_per_A / spec.motor.resistance_ohm}
    rows = [("grey", "grey", None, False), ("grey K/R", "grey", kr, False), ("structured", "structured", None, False),
            ("black", "black", None, False)]
    if args.friction:
        rows.append(("grey fric", "grey", kr, True))
    for label, method, fixed, fric in rows:
        D = fit_run
        t0 = time.perf_counter()
        r = identify(D["t"], D["u"], D["x"], D["theta"], D["e"], method=method, spec=spec, controller=ctrl(),
                     chain=chain, fixed=fixed, friction=fric)
        wall = time.perf_counter() - t0
        if not fric:
            worst = max(worst, wall)
        V = val_run
        fit, _, _ = validate(r.A, r.B, V["t"], V["u"], V["x"], V["theta"], V["e"], controller=ctrl(), chain=chain,
                             grey=(r.parameters, spec) if fric else None)
        truth = dict(ref)
        if fric:    # the friction law's truth: A[3,3] has the viscous part; the Coulomb levels beside it
            mf, k_r = spec.motor_friction, kr["K_over_R_N_m_per_V"]
            truth["A[3,3]"] = -(mf.viscous_N_m_s_per_rad + k_r * spec.motor.back_emf_V_s_per_rad) / spec.inertia_total_kg_m2
        errs = ", ".join(f"{k} {100 * (r.entry(k) / v - 1):+.2f} %" for k, v in truth.items())
        if fric:
            errs += "".join(f", {k} {100 * (r.parameters[k] / getattr(spec.motor_friction, k) - 1):+.2f} %"
                            for k in ("coulomb_positive_N_m", "coulomb_negative_N_m"))
        extra = ""
        if method == "grey":
            c, se = r.parameters["coupling_length_m"], r.stderr["coupling_length_m"]
            extra = f"; c = {1e3 * c:.2f} +- {1e3 * se:.2f} mm"
        print(f"{label:10s} {wall:5.2f} s wall  ({errs}{extra})")
        print(f"{'':10s} fit x {r.fit_percent['x']:.1f} %, theta {r.fit_percent['theta']:.1f} % (fitting run); "
              f"x {fit['x']:.1f} %, theta {fit['theta']:.1f} % (validation run)")
    print(f"slowest method: {worst:.2f} s for 20 s of 1 kHz data (target <= 5 s)")
    return 0 if worst <= 5.0 else 1


def _ball() -> int:
    import tempfile
    from pathlib import Path

    from ballbeam.control.identify import identify_ball
    from ballbeam.control.presets import preset
    from ballbeam.control.runtime import make_controller
    from ballbeam.models.foreign_log import ImportOptions, import_log
    from ballbeam.models.runlog import read_log
    from ballbeam.models.spec import load_spec
    from ballbeam.twin.scenario import Reference, Scenario
    from ballbeam.twin.sim import simulate

    spec = load_spec()
    run = simulate(spec, make_controller(preset(spec, "4.4.2"), 1e-3, spec.motor_voltage_limit_V),
                   Scenario(duration_s=40.0, reference=Reference(kind="square", amplitude=0.1, period_s=8.0)),
                   plant="twin", seed=5)
    with tempfile.TemporaryDirectory() as d:
        src = run.write_log(Path(d) / "twin.csv")
        import_log(src, Path(d) / "lab.csv", ImportOptions(resample_dt_s=0.1))
        _, data = read_log(Path(d) / "lab.csv", require=("t", "x", "theta"))
    t0 = time.perf_counter()
    r = identify_ball(data["t"], data["x"], data["theta"], g=spec.environment.gravity_m_s2)
    wall = time.perf_counter() - t0
    rf, se = r.parameters["rolling_factor"], r.stderr["rolling_factor"]
    print(f"ball row on {len(data['t'])} samples at 10 Hz: {wall:.2f} s wall; rolling factor {rf:.4f} +- {se:.4f} "
          f"against the twin's {spec.rolling_factor:.4f} ({100 * (rf / spec.rolling_factor - 1):+.2f} %); held-out "
          f"10-step prediction fit {r.prediction_fit_pct['10']:.1f} % (without the angle "
          f"{r.baseline_fit_pct['10']:.1f} %); warnings: {r.warnings or 'none'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
