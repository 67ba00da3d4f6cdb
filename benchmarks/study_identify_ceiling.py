"""The free-run fit a perfect model can reach on a closed-loop log with friction (issue 14, README "Identifying a rig").

The log: the MuJoCo twin (full chain and noise, the motor's friction and the dead-zone compensation on) under
the Sec. 5.3.1 state feedback plus band-limited noise excitation (order 8), 20 s at 1 kHz, noise seed 12. For
each excitation (rms, cutoff, excitation seed) the fit (Ch. 5's fit %, x / theta) on that log of:

* ``noise``: ``fit_ceiling_percent`` on x, the fit of the true signal through the 1 mm white position noise alone;
* ``twin, x0 +1 um``: the twin again with the same noise sequence but the ball started 1 um off (how much the
  stick-slip under feedback amplifies a tiny perturbation over 20 s);
* ``twin, other noise``: the twin again with another noise seed (13): a perfect model with noise of its own;
* ``twin, no noise``: the twin again without noise: a perfect deterministic model, i.e. the ceiling of a
  free-run simulation of the loop, which cannot know the log's unmeasured noise;
* ``identified`` (with ``--identify``): ``identify --method grey --friction`` (K/R held at the datasheet's)
  fitted on another log (excitation seed + 10, noise seed 11), its free-run closed-loop fit on this one;
* how far the log gets: max abs x, max abs theta (the beam's range is +-30 deg, Table 3.1; the twin has no stop).

    python benchmarks/study_identify_ceiling.py [--rms 1,2.5] [--cutoff 12,12] [--seeds 1,2,3] [--identify]

``--rms`` and ``--cutoff`` pair up; each pair runs with every excitation seed. Prints one markdown table.
"""

from __future__ import annotations

import argparse


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rms", default="1,2.5", help="excitation rms (V), one per excitation (default 1,2.5)")
    ap.add_argument("--cutoff", default="12,12", help="excitation cutoff (Hz), one per excitation (default 12,12)")
    ap.add_argument("--seeds", default="1,2,3", help="excitation seeds, each with every excitation (default 1,2,3)")
    ap.add_argument("--identify", action="store_true", help="also identify a model and fit it (default: off)")
    args = ap.parse_args(argv)
    rms = [float(v) for v in args.rms.split(",")]
    cut = [float(v) for v in args.cutoff.split(",")]
    seeds = [int(v) for v in args.seeds.split(",")]
    if len(rms) != len(cut):
        ap.error("--rms and --cutoff need as many entries")

    import numpy as np

    from ballbeam.control.deadzone import DeadZoneCompensator
    from ballbeam.control.excitation import bandlimited_noise
    from ballbeam.control.identify import LoopChain, fit_ceiling_percent, fit_percent, identify, validate
    from ballbeam.control.presets import preset
    from ballbeam.control.runtime import make_controller
    from ballbeam.models.spec import load_spec
    from ballbeam.twin.scenario import Reference, Scenario
    from ballbeam.twin.sim import Chain, simulate

    spec = load_spec()
    d = preset(spec, "5.3.1")
    dt = 1e-3
    m = spec.motor
    kr = m.torque_constant_N_m_per_A / m.resistance_ohm

    def ctrl():
        return make_controller(d, dt, spec.motor_voltage_limit_V,
                               deadzone=DeadZoneCompensator(polarity=spec.motor_friction.polarity))

    def run(exc, seed, chain=Chain(), x0=0.0):
        r = simulate(spec, ctrl(), Scenario(duration_s=20.0, reference=Reference(amplitude=0.0), excitation_V=exc,
                                            x0_m=x0), plant="twin", chain=chain, seed=seed)
        return r.data, r.left_beam

    def pair(a, b):
        return f"{fit_percent(a['x'], b['x']):.1f} / {fit_percent(a['theta'], b['theta']):.1f}"

    def identified(r_V, c_Hz, s, log):
        F, _ = run(bandlimited_noise(20.0, dt, cutoff_Hz=c_Hz, order=8, rms_V=r_V, seed=s + 10), 11)
        chain = LoopChain.from_spec(spec)
        res = identify(F["t"], F["u"], F["x"], F["theta"], F["e"], method="grey", spec=spec, controller=ctrl(),
                       chain=chain, friction=True, fixed={"K_over_R_N_m_per_V": kr})
        fit, _, _ = validate(res.A, res.B, log["t"], log["u"], log["x"], log["theta"], log["e"], controller=ctrl(),
                             chain=chain, grey=(res.parameters, spec))
        return f"{fit['x']:.1f} / {fit['theta']:.1f}"

    print("Fit (x / theta, %) on a 20 s closed-loop log of the twin (5.3.1, friction and compensation on, noise seed 12)")
    print("| excitation | noise | twin, x0 +1 um | twin, other noise | twin, no noise |"
          + (" identified |" if args.identify else "") + " max abs x, max abs theta |")
    print("|---|---|---|---|---|" + ("---|" if args.identify else "") + "---|")
    for r_V, c_Hz in zip(rms, cut):
        for s in seeds:
            exc = bandlimited_noise(20.0, dt, cutoff_Hz=c_Hz, order=8, rms_V=r_V, seed=s)
            log, left = run(exc, 12)
            label = f"{r_V:g} V rms, {c_Hz:g} Hz, seed {s}"
            if left:
                print(f"| {label} | the ball left the beam |")
                continue
            ceil = fit_ceiling_percent(log["x"], spec.noise.position_std_m)
            pert, _ = run(exc, 12, x0=1e-6)
            other, _ = run(exc, 13)
            quiet, _ = run(exc, 0, Chain(noise=False))
            idf = f" {identified(r_V, c_Hz, s, log)} |" if args.identify else ""
            print(f"| {label} | {ceil:.1f} / - | {pair(log, pert)} | {pair(log, other)} | {pair(log, quiet)} |{idf} "
                  f"{1e3 * np.max(np.abs(log['x'])):.0f} mm, {np.degrees(np.max(np.abs(log['theta']))):.1f} deg |",
                  flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
