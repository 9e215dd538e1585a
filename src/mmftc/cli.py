"""The command line: a thin layer over the library.

    mmftc paper --out DIR
    mmftc bench [--json FILE]
    mmftc run SCENARIO --controller NAME --out DIR
    mmftc scenarios
    mmftc controllers
    mmftc vehicle [--preset NAME] [--surface NAME] [--layout NAME]
    mmftc robustness [--speeds 10,20,30]
    mmftc modes --out DIR [--controllers oracle,mpc,passive]
    mmftc modeset --out FILE [--features residual|tracking]
    mmftc recognition --out DIR [--modeset FILE | --features residual|tracking]
    mmftc export-fmu (--controller NAME [--set PARAM=VALUE ...] | --plant) --out FILE.fmu [--force]

A user mistake (an unknown name, a bad file, a value out of range) prints one
line naming what is wrong and what is allowed, and exits with status 2.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import time
from pathlib import Path

from mmftc.errors import UserInputError

EXIT_USER_ERROR = 2
EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 143


class Terminated(KeyboardInterrupt):
    """SIGTERM, handled like Ctrl-C (the same clean stop), with exit status 143."""


def _on_sigterm(signum, frame):
    raise Terminated()


def _warn(msg: str) -> None:
    print(f"mmftc: warning: {msg}", file=sys.stderr)


def _staged(args):
    """The output folder of a command, checked before any work (``atomic.StagedFolder``)."""
    from mmftc.atomic import StagedFolder
    return StagedFolder(args.out, force=getattr(args, "force", False))


def _say_replaced(staged) -> None:
    if staged.replaced:
        print(f"  replaced the earlier results in {staged.final} (--force)")


def _progress_bar(label: str, stream=None):
    stream = stream or sys.stderr
    tty = stream.isatty()
    state = {"last": -1}

    def update(done: int, total: int) -> None:
        pct = int(100 * done / max(total, 1))
        if tty:
            if pct != state["last"]:
                bar = "#" * (pct // 4)
                stream.write(f"\r{label} [{bar:<25}] {pct:3d}% ({done}/{total})")
                if done >= total:
                    stream.write("\n")
                stream.flush()
        elif done >= total or pct // 25 != state["last"] // 25:
            stream.write(f"{label}: {done}/{total} steps\n")
        state["last"] = pct

    return update


def _controller_names(text: str, option: str = "--controllers") -> list[str]:
    """Comma-separated controller names, each checked against the registry; none, or one named
    twice, is a UserInputError."""
    from mmftc.control.registry import check_controller_names, controller_names
    names = [c.strip() for c in text.split(",") if c.strip()]
    if not names:
        raise UserInputError(f"{option} {text!r} names no controller; allowed: a comma-separated list of "
                             f"{', '.join(controller_names())}")
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise UserInputError(f"{option} {text!r} names {', '.join(twice)} more than once; give each controller once")
    return check_controller_names(names)


def _settings_for(names: list[str], settings: list[str]) -> dict[str, dict]:
    """``--set [CONTROLLER:]PARAM=VALUE`` for several controllers: with a controller named, for
    that one; without, for every one of ``names`` that has the parameter (at least one must)."""
    from mmftc.control.registry import controller_params, parse_settings

    out: dict[str, list[str]] = {n: [] for n in names}
    for s in settings:
        head, eq, _ = s.partition("=")
        target, colon, param = head.partition(":")
        if colon:
            if target not in out:
                raise UserInputError(f"--set {s!r}: controller {target!r} is not in this run; "
                                     f"its controllers: {', '.join(names)}")
            out[target].append(s[len(target) + 1:])
            continue
        having = [n for n in names if any(p.name == head.strip() for p in controller_params(n))]
        if not eq or not having:
            allowed = sorted({p.name for n in names for p in controller_params(n)})
            raise UserInputError(f"--set {s!r}: no controller of this run has a parameter {head.strip()!r}; "
                                 f"their parameters: {', '.join(allowed)}")
        for n in having:
            out[n].append(s)
    return {n: parse_settings(n, v) for n, v in out.items() if v}


def cmd_run(args: argparse.Namespace) -> int:
    from mmftc.control.registry import entry, parse_settings
    from mmftc.sim.scenario import load_scenario

    entry(args.controller)
    params = parse_settings(args.controller, args.set)
    scenario = load_scenario(args.scenario)
    if args.sensors is not None:
        from mmftc.sim.scenario import with_sensors
        scenario = with_sensors(scenario, args.sensors)
    from mmftc.sim.build import controller_for
    controller = controller_for(args.controller, scenario, **params)
    staged = _staged(args)
    with staged as tmp:
        written = _run_into(Path(tmp), scenario, controller, args, params)
    final = Path(args.out)
    for p in written:
        print(f"  wrote {final / Path(p).relative_to(tmp)}")
    _say_replaced(staged)
    return 0


def _run_into(out: Path, scenario, controller, args, params) -> list[Path]:
    from mmftc.report.run import write_run
    from mmftc.sim.loop import simulate

    progress = None if args.quiet else _progress_bar(f"{scenario.name} / {args.controller}")
    traj = simulate(scenario, controller, progress=progress)
    record, written = write_run(out, traj, scenario, args.controller, params, figures=not args.no_figure)
    metrics, crit = record["metrics"], record.get("criteria")
    if crit:
        print("  manoeuvre criteria: " + ", ".join(
            f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}" for k, v in crit.items()))
    print(f"{scenario.name} with {args.controller}: {len(traj)} steps, "
          f"{'stable' if metrics['stable'] else 'DIVERGED: ' + traj.meta['divergence_reason']}")
    print(f"  yaw-rate error max {metrics['yaw_rate_error_max']:.4g} rad/s, "
          f"alpha_f error max {metrics['alpha_f_error_max']:.4g} rad, "
          f"slip ratio max {metrics['slip_ratio_max']:.4g}, in stable range {metrics['in_stable_range']}, "
          f"QP fallbacks {metrics['qp_fallbacks']}")
    return written


def _delay_arg(text: str) -> int:
    """--delay-steps: an integer (the range is checked by the command, with its own message)."""
    try:
        return int(text.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed: must be an integer in 0..5 "
                                         "(control periods)") from None


def cmd_paper(args: argparse.Namespace) -> int:
    from mmftc.paper import CONTROLLERS, TESTS, run_paper

    from mmftc.sim.scenario import MAX_STEPS

    names = _controller_names(args.controllers) if args.controllers is not None else list(CONTROLLERS)
    params = _settings_for(names, args.set)
    if args.steps is not None and not 1 <= args.steps <= MAX_STEPS:
        raise UserInputError(f"--steps = {args.steps} is not allowed: must be in [1, {MAX_STEPS}]")
    from mmftc.params import MAX_DELAY_STEPS
    if not 0 <= args.delay_steps <= MAX_DELAY_STEPS:
        raise UserInputError(f"--delay-steps = {args.delay_steps} is not allowed: must be an integer in "
                             f"0..{MAX_DELAY_STEPS} (control periods)")
    bars: dict = {}

    def progress(label, done, total):
        if label not in bars:
            bars[label] = _progress_bar(label)
        bars[label](done, total)

    staged = _staged(args)
    summary = run_paper(args.out, names, TESTS, steps=args.steps, progress=None if args.quiet else progress,
                        params=params, staged=staged, sensors=args.sensors, delay_steps=args.delay_steps)
    out = Path(args.out)
    for test, by in summary["tests"].items():
        print(f"{test}: " + "; ".join(
            f"{c} yaw err max {m['yaw_rate_error_max']:.4f}, mode acc "
            f"{'-' if m['mode_accuracy'] is None else format(m['mode_accuracy'], '.2f')}"
            + ("" if m.get("sideslip_estimate_error_rms") is None
               else f", beta estimate err {m['sideslip_estimate_error_rms']:.2g} rad")
            + ("" if m["stable"] else ", DIVERGED") for c, m in by.items()))
    print(f"wrote {out / 'summary.json'}, {out / 'report.md'}, {out / 'figures'}/, {out / 'trajectories'}/")
    _say_replaced(staged)
    return 0


def cmd_warmup(args: argparse.Namespace) -> int:
    """Compile every compiled path once (``mmftc.warmup``), with a progress bar."""
    from mmftc._jit import AVAILABLE, cache_dir
    from mmftc.warmup import PARTS, warmup

    if not AVAILABLE:
        print("numba is not installed: mmftc runs its numpy reference paths, nothing to compile")
        return 0
    print(f"mmftc: compiling {len(PARTS)} parts once for this machine into {cache_dir()} (NUMBA_CACHE_DIR "
          "overrides it); later runs read them from there")
    bar = _progress_bar("warmup")
    times = warmup(None if args.quiet else lambda name, done, total: bar(done, total))
    for name, cpu in times.items():
        if name != "total":
            print(f"  {name:<24} {cpu:6.1f} s CPU")
    print(f"warm: {times['total']:.1f} s CPU in all")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from mmftc.bench import print_results, run_bench

    if args.repeat < 5:
        raise UserInputError(f"--repeat = {args.repeat}: must be >= 5")
    if args.json is not None:
        from mmftc.atomic import check_output_file
        check_output_file(args.json, "--json")
    print_results(run_bench(args.repeat, quick=args.quick, campaign=False if args.no_campaign else None,
                            cold_start=not args.no_cold_start), args.json)
    if args.json:
        print(f"wrote {args.json}")
    return 0


def cmd_scenarios(args: argparse.Namespace) -> int:
    from mmftc.sim.scenario import shipped_scenarios

    items = shipped_scenarios()
    w = max(len(k) for k in items)
    for name, desc in items.items():
        print(f"{name:<{w}}  {desc}")
    return 0


def cmd_controllers(args: argparse.Namespace) -> int:
    from mmftc.control.registry import controller_params, controller_summaries, entry

    if args.params:
        e = entry(args.params)
        print(f"{e.name}: {e.summary}")
        if e.fixed:
            print("fixed: " + ", ".join(f"{k} = {v!r}" for k, v in e.fixed.items()))
        ps = controller_params(e.name)
        if not ps:
            print("no parameters")
            return 0
        w = max(len(p.name) for p in ps)
        print(f"parameters (mmftc run SCENARIO --controller {e.name} --set NAME=VALUE):")
        for p in ps:
            print(f"  {p.name:<{w}}  default {p.default!r}; {p.allowed()}; {p.help}")
        return 0
    items = controller_summaries()
    w = max(len(k) for k in items)
    for name, desc in items.items():
        print(f"{name:<{w}}  {desc}")
    return 0


def cmd_vehicle(args: argparse.Namespace) -> int:
    import dataclasses

    from mmftc.params import TYRE_SETS, vehicle_preset
    from mmftc.vehicle.summary import vehicle_summary

    veh = vehicle_preset(args.preset, args.surface, args.layout)
    print(f"vehicle preset {veh.name!r} on {veh.tyre.name!r}, layout {veh.layout!r} (SI units)")
    pj = TYRE_SETS[veh.tyre_set]
    print(f"  tyre set {veh.tyre_set!r}: " + ("MathWorks' constant Magic Formula sets (docs/model.md)" if pj is None
                                            else pj.source))
    for group in (veh.body, veh.limits, veh.stability):
        print(f"[{type(group).__name__}]")
        for f in dataclasses.fields(group):
            print(f"  {f.name:<20} {getattr(group, f.name):.6g}")
    print("[tyre]")
    for d, mf in (("longitudinal", veh.tyre.longitudinal), ("lateral", veh.tyre.lateral)):
        print(f"  {d:<12} B {mf.B:g}  C {mf.C:g}  D {mf.D:g}  E {mf.E:g}  pK2 {mf.pK2:g}  pK3 {mf.pK3:g}  "
              f"Fz0 {mf.Fz0:g} N  peak slip at Fz0 {mf.peak_slip:.4f}")
    ds = vehicle_summary(veh)
    print("[derived]")
    print(f"  static loads fl fr rl rr   {', '.join(f'{x:.1f}' for x in ds.static_loads)} N "
          f"(front axle {100 * ds.front_weight_share:.1f} % of the weight)")
    print(f"  lateral peak slip f / r    {ds.peak_slip_front:.4f} / {ds.peak_slip_rear:.4f} rad")
    print(f"  cornering stiffness C_f    {ds.C_af:.1f} N/rad (front axle, eq. 6)")
    print(f"  cornering stiffness C_r    {ds.C_ar:.1f} N/rad (rear axle, eq. 6)")
    print(f"  slip stiffness C_k         {', '.join(f'{c:.1f}' for c in ds.C_k)} N (eq. 4)")
    print(f"  understeer gradient K      {ds.understeer_gradient:.4e} s^2/m^2  "
          f"(K L = {ds.understeer_deg_per_g:.2f} deg/g)")
    if ds.characteristic_speed is not None:
        print(f"  characteristic speed       {ds.characteristic_speed:.1f} m/s")
    for v, gain in ds.yaw_rate_gains:
        print(f"  yaw-rate gain at {v:>4.0f} m/s   {gain:.4f} 1/s")
    print(f"  roll gradient              {ds.roll_gradient_deg_per_g:.2f} deg/g")
    print(f"  roll natural frequency     {ds.roll_frequency:.2f} Hz")
    return 0


def cmd_robustness(args: argparse.Namespace) -> int:
    from mmftc.control.robustness import RELATIVE_TOL, robustness_report
    from mmftc.params import check_friction, vehicle_preset

    veh = vehicle_preset(args.preset, args.surface)
    try:
        mu = None if args.mu is None else check_friction(args.mu, "--mu")
    except ValueError as e:
        raise UserInputError(str(e)) from None
    speeds = _float_list(args.speeds, "--speeds", low=2.0, high=80.0)
    if args.json is not None:
        from mmftc.atomic import check_output_file
        check_output_file(args.json, "--json")
    rows = robustness_report(veh, Ts=0.05, speeds=speeds, mu=mu)
    print("Robustness of each mode's LQR-MPC design (Section 3.3), Ts = 0.05 s, scaled coordinates")
    print(f"{'mode':>4} {'speed':>6} {'mu':>5} {'phi min eig':>12} {'phi max eig':>12} "
          f"{'rho(A_cl)':>10} {'max eig dV':>12}  robust")
    ok = True
    for r in rows:
        ok &= r.robust
        print(f"{r.mode:>4} {r.speed:>6.1f} {r.mu:>5.2f} {r.phi_min_eigenvalue:>12.3e} {r.phi_max_eigenvalue:>12.3e} "
              f"{r.spectral_radius:>10.4f} {r.lyapunov_max_eigenvalue:>12.3e}  {'yes' if r.robust else 'NO'}")
    print(f"(phi >= 0 and dV = A_cl' phi A_cl - phi <= 0 to within {RELATIVE_TOL:g} of phi's largest eigenvalue; "
          "see docs/controllers.md)")
    if args.json:
        from mmftc.sim.trajectory import atomic_write_json
        atomic_write_json(args.json, [dict(r.__dict__, robust=r.robust) for r in rows])
    return 0 if ok else 1


def cmd_modes(args: argparse.Namespace) -> int:
    names = _controller_names(args.controllers)
    if args.duration <= args.onset:
        raise UserInputError(f"--duration = {args.duration:g} s is not allowed with --onset = {args.onset:g} s: "
                             "the run must last past the mode onset (--duration > --onset)")
    staged = _staged(args)
    with staged as tmp:
        _modes_into(Path(tmp), names, args)
    out = Path(args.out)
    print(f"wrote {out / 'modes.md'} and {out / 'modes.json'}")
    _say_replaced(staged)
    return 0


def _modes_into(out: Path, names, args) -> None:
    from mmftc.sim.trajectory import atomic_write_json, atomic_write_text
    from mmftc.studies import mode_hold_markdown, mode_hold_study

    progress = None if args.quiet else _progress_bar("modes", )
    rows = mode_hold_study(names, speed=args.speed, steer_deg=args.steer_deg, onset=args.onset,
                           duration=args.duration, progress=progress)
    md = mode_hold_markdown(rows, names)
    header = (f"Each typical mode held from {args.onset:g} s on a left turn at {args.speed:g} m/s "
              f"({args.steer_deg:g} deg road-wheel step at 0.5 s), {args.duration:g} s in all; "
              f"yaw-rate errors |gamma - gamma_r| in rad/s over the samples from the onset on.\n\n")
    atomic_write_text(out / "modes.md", header + md)
    atomic_write_json(out / "modes.json", rows)
    print(header + md)


def cmd_modeset(args: argparse.Namespace) -> int:
    from mmftc.atomic import check_output_file
    from mmftc.calibration import Calibration, build_modeset, write_modeset
    from mmftc.recognizer.modeset import feature_controller

    if args.controller is not None:
        _controller_names(args.controller)
        feature_controller(args.features, args.controller, "--controller")
    check_output_file(args.out)
    cal = Calibration(controller=args.controller, speed=args.speed, steer_deg=args.steer_deg, features=args.features)
    progress = None if args.quiet else _progress_bar("modeset")
    ms = build_modeset(cal, progress)
    js, fis = write_modeset(ms, args.out)
    print(f"Typical operating mode set (our Table 3), {args.features} features: their intervals per mode")
    print(f"{'mode':>4}  " + "  ".join(f"{f:>24}" for f in ms["features"]))
    for m, d in ms["intervals"].items():
        print(f"{m:>4}  " + "  ".join(f"[{d[f][0]:>10.4g}, {d[f][1]:>10.4g}]" for f in ms["features"]))
    print("levels:", "; ".join(f"{f}: " + ", ".join(f"{lv}={g}" for lv, g in ms["groups"][f].items())
                               for f in ms["features"]))
    print(f"wrote {js} and {fis}")
    return 0


def cmd_recognition(args: argparse.Namespace) -> int:
    from mmftc.recognizer.modeset import check_modeset_file, feature_controller, feature_set_of, load_modeset
    from mmftc.recognizer.recognizer import FuzzyRecognizer, ResidualFuzzyRecognizer

    features = args.features
    if args.modeset is not None:
        check_modeset_file(args.modeset)
        try:
            in_file = feature_set_of(load_modeset(args.modeset))
        except AttributeError:
            raise UserInputError(f"--modeset {args.modeset}: not a mode set file (not a JSON object)") from None
        if features is not None and features != in_file:
            raise UserInputError(f"--features {features} is not allowed with --modeset {args.modeset}: "
                                 f"that mode set is made for the {in_file} features")
        features = in_file
    features = features or "residual"
    if args.controller is not None:
        _controller_names(args.controller)
    args.controller = feature_controller(features, args.controller, "--controller")
    try:
        cls = ResidualFuzzyRecognizer if features == "residual" else FuzzyRecognizer
        rec = cls.from_modeset(args.modeset)
    except (KeyError, TypeError, ValueError, IndexError) as e:
        if isinstance(e, UserInputError):
            raise
        raise UserInputError(f"--modeset {args.modeset}: not a mode set file ({type(e).__name__}: "
                             f"{str(e)[:80]})") from None
    staged = _staged(args)
    with staged as tmp:
        _recognition_into(Path(tmp), rec, args)
    out = Path(args.out)
    print(f"wrote {out / 'recognition.md'} and {out / 'recognition.json'}")
    _say_replaced(staged)
    return 0


def _recognition_into(out: Path, rec, args) -> None:
    from mmftc.sim.trajectory import atomic_write_json, atomic_write_text
    from mmftc.studies import recognition_markdown, recognition_study

    progress = None if args.quiet else _progress_bar("recognition")
    res = recognition_study(rec, args.controller, settle=args.settle, progress=progress,
                            speed=args.speed, steer_deg=args.steer_deg)
    head = (f"Recognition with each typical mode held from 2 s (left turn at {args.speed:g} m/s, "
            f"{args.steer_deg:g} deg step at 0.5 s, controller {args.controller}, recognizer {rec.name}, mode set "
            f"{args.modeset or 'shipped'}); samples from {2 + args.settle:g} s to 6 s; "
            "rows: true mode, columns: argmax lambda.\n\n")
    md = head + recognition_markdown(res)
    atomic_write_text(out / "recognition.md", md)
    atomic_write_json(out / "recognition.json", res)
    print(md)


def _campaign_progress(stream=None):
    stream = stream or sys.stderr
    tty = stream.isatty()
    state = {"last": -1.0}

    def update(done: int, failed: int, total: int, eta: float | None) -> None:
        now = time.monotonic()
        if not tty and done < total and now - state["last"] < 10.0 and state["last"] >= 0:
            return
        state["last"] = now
        left = "-" if eta is None else (f"{eta / 60:.0f} min" if eta >= 120 else f"{eta:.0f} s")
        pct = int(100 * done / max(total, 1))
        line = f"campaign [{'#' * (pct // 4):<25}] {done}/{total} done, {failed} failed, {left} left"
        if tty:
            stream.write("\r" + line + ("\n" if done >= total else ""))
        else:
            stream.write(line + "\n")
        stream.flush()

    return update


def cmd_campaign(args: argparse.Namespace) -> int:
    from mmftc.campaign import Campaign, load_campaign_file
    from mmftc.campaign.folder import check_campaign_out, claim_campaign_folder
    from mmftc.campaign.runner import check_scheduler_address

    if args.workers is not None and not 1 <= args.workers <= 1024:
        raise UserInputError(f"--workers = {args.workers} is not allowed: must be in [1, 1024]")
    if args.scheduler is not None:
        check_scheduler_address(args.scheduler)
    check_campaign_out(args.out)
    spec, folder = load_campaign_file(args.spec)
    if args.scheduler is not None and not args.dry_run:
        from mmftc.campaign.runner import probe_scheduler
        probe_scheduler(args.scheduler)      # before anything is written: a clear line, not a hang
    camp = Campaign(spec, args.out, folder, warn=_warn)
    said = claim_campaign_folder(args.out, camp.hash, force=args.force, dry_run=args.dry_run)
    if said:
        print(said)
    if args.dry_run:
        from collections import Counter
        by = Counter(r.params["family"] for r in camp.runs)
        print(f"campaign {spec.name}: {len(camp.runs)} runs, {len(spec.controllers)} controllers "
              f"({', '.join(spec.controllers)}); nothing run")
        for fam, n in by.items():
            print(f"  {fam:<24} {n} runs")
        done = len(camp.done_rows()) if (Path(args.out) / "campaign.json").exists() else 0
        camp.warn_bad_rows()
        if done:
            print(f"  {done} already written in {args.out}")
        return 0
    workers = args.workers or os.cpu_count() or 1
    where = f"the Dask cluster at {args.scheduler}" if args.scheduler else f"{workers} local worker(s)"
    print(f"campaign {spec.name}: {len(camp.runs)} runs ({len(spec.controllers)} controllers) on {where}")
    try:
        counts = camp.run(workers=workers, scheduler=args.scheduler, retry_failed=args.retry_failed,
                          progress=None if args.quiet else _campaign_progress())
    except KeyboardInterrupt as e:
        done = len(camp.done_rows())
        print(f"\nmmftc: campaign stopped{' (SIGTERM)' if isinstance(e, Terminated) else ''} with "
              f"{done}/{len(camp.runs)} runs written in {args.out}; run the same command again to finish it",
              file=sys.stderr)
        return EXIT_TERMINATED if isinstance(e, Terminated) else EXIT_INTERRUPTED
    counts["workers"] = "dask" if args.scheduler else workers
    rows = camp.rows()
    camp.warn_bad_rows()
    if len(rows) != len(camp.runs):   # a row written now did not read back: never a table that misses a run
        print(f"mmftc: error: {len(camp.runs) - len(rows)} of {len(camp.runs)} runs have no valid row in "
              f"{camp.runs_dir}; results.parquet not written: run the same command again", file=sys.stderr)
        return 1
    written = camp.write_table(csv=args.csv, rows=rows)
    from mmftc.campaign.report import load_folder, write_outputs
    rows = load_folder(args.out)[0]      # the table's rows: what campaign-report reads, so it rebuilds the same
    s, more = write_outputs(rows, Path(args.out), spec.name, counts, figures=not args.no_figures)
    written += more
    print(f"{len(rows)} runs written ({counts['ran']} run now in {counts['wall_s']:.1f} s, "
          f"{counts['skipped']} already done), {s['failed']} failed")
    for c, st in s["controllers"].items():
        y = st["yaw_rate_error_max"] or {}
        share = "-" if st["stable_share"] is None else f"{st['stable_share']:.3f}"
        print(f"  {c:<12} stable {share}, yaw-rate error max p50 {y.get('p50', float('nan')):.4g} "
              f"p90 {y.get('p90', float('nan')):.4g} rad/s")
    for p in written:
        print(f"  wrote {p}")
    return 0


def cmd_campaign_report(args: argparse.Namespace) -> int:
    """Rebuild a campaign folder's summary, figures and summary.html from its rows (nothing is run)."""
    from mmftc.campaign.report import load_folder, write_outputs

    rows, name, wall = load_folder(args.folder)
    s, written = write_outputs(rows, Path(args.folder), name, wall)
    print(f"campaign {name}: {len(rows)} rows read, nothing run")
    for p in written:
        print(f"  wrote {p}")
    return 0


def cmd_export_fmu(args: argparse.Namespace) -> int:
    """An FMI 2.0 co-simulation FMU of a controller or of the 8DOF plant (docs/interop.md)."""
    from mmftc.interop.export import export_controller_fmu, export_plant_fmu

    if (args.controller is None) == (not args.plant):
        raise UserInputError("export-fmu: give exactly one of --controller NAME and --plant")
    if args.plant:
        if args.set:
            raise UserInputError("export-fmu --plant: --set is for a controller's parameters")
        out = export_plant_fmu(args.out, preset=args.preset, surface=args.surface,
                               initial_speed=args.initial_speed, force=args.force)
        print(f"wrote {out}: mmftc's 8DOF plant ({args.preset}, {args.surface}), FMI 2.0 co-simulation")
    else:
        from mmftc.control.registry import entry, parse_settings
        entry(args.controller)
        params = parse_settings(args.controller, args.set)
        out = export_controller_fmu(args.controller, args.out, params, Ts=args.Ts, preset=args.preset,
                                    surface=args.surface, force=args.force)
        print(f"wrote {out}: controller {args.controller!r} (Ts {args.Ts:g} s, {args.preset}, {args.surface}), "
              "FMI 2.0 co-simulation")
    print("  it runs in the host's Python, which needs mmftc installed (pip install 'mmftc[fmi]')")
    return 0


def _float_list(text: str, name: str, low: float, high: float) -> list[float]:
    try:
        vals = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise UserInputError(f"{name} = {text!r} is not allowed: must be numbers separated by commas") from None
    if not vals or any(not (low <= v <= high) for v in vals):
        raise UserInputError(f"{name} = {text!r} is not allowed: each must be in [{low:g}, {high:g}]")
    return vals


def _positive(name: str, low: float, high: float):
    def conv(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} = {text!r}: must be a number") from None
        if not (low <= v <= high):
            raise argparse.ArgumentTypeError(f"{name} = {text!r}: must be in [{low:g}, {high:g}]")
        return v
    return conv


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="mmftc", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    r = sub.add_parser("run", help="run one scenario with one controller")
    r.add_argument("scenario", help="a shipped scenario name (see 'mmftc scenarios') or a TOML file")
    r.add_argument("--controller", "-c", default="passive", help="controller name (see 'mmftc controllers')")
    r.add_argument("--out", "-o", required=True, help="output folder")
    r.add_argument("--set", action="append", default=[], metavar="PARAM=VALUE",
                   help="a controller parameter (repeatable; see 'mmftc controllers --params NAME')")
    r.add_argument("--force", action="store_true", help="replace a used output folder whole")
    r.add_argument("--sensors", choices=("ideal", "production"), default=None,
                   help="read the scenario through this sensor set (default: its [sensors] table's)")
    r.add_argument("--no-figure", action="store_true", help="skip the figure")
    r.add_argument("--quiet", "-q", action="store_true", help="no progress bar")
    r.set_defaults(func=cmd_run)

    pp = sub.add_parser("paper", help="reproduce the paper's Tests 1 and 2 with every controller")
    pp.add_argument("--out", "-o", required=True, help="output folder")
    pp.add_argument("--controllers", default=None, help="comma separated (default: all of the report)")
    pp.add_argument("--steps", type=int, default=None, help="shorten each test to this many samples")
    pp.add_argument("--delay-steps", type=_delay_arg, default=0, metavar="K",
                    help="every command reaches the actuators K control periods late (0..5; every "
                         "controller that can compensates it; default 0)")
    pp.add_argument("--set", action="append", default=[], metavar="[CONTROLLER:]PARAM=VALUE",
                    help="a controller parameter, for one controller or every one that has it (repeatable)")
    pp.add_argument("--force", action="store_true", help="replace a used output folder whole")
    pp.add_argument("--sensors", choices=("ideal", "production"), default="ideal",
                    help="ideal: the exact state (the paper's); production: a series car's sensors and the "
                         "state estimator (docs/sensors.md)")
    pp.add_argument("--quiet", "-q", action="store_true")
    pp.set_defaults(func=cmd_paper)

    wu = sub.add_parser("warmup", help="compile every compiled path once, ahead of the first run")
    wu.add_argument("--quiet", "-q", action="store_true")
    wu.set_defaults(func=cmd_warmup)

    bn = sub.add_parser("bench", help="speed figures (medians, with the machine)")
    bn.add_argument("--json", default=None, help="also write them to this JSON file")
    bn.add_argument("--repeat", type=int, default=200)
    bn.add_argument("--quick", action="store_true", help="fewer sizes (for a smoke run)")
    bn.add_argument("--no-campaign", action="store_true",
                    help="skip campaign_speedup_2_workers (a 498-run campaign on 1 and 2 workers, ~1.5 min)")
    bn.add_argument("--no-cold-start", action="store_true",
                    help="skip cold_start_cpu_s / warm_start_cpu_s (two child runs, ~0.5 min)")
    bn.set_defaults(func=cmd_bench)

    cp = sub.add_parser("campaign", help="run a fault-injection campaign (a TOML spec) in parallel, resumable")
    cp.add_argument("spec", help="campaign spec file (TOML), or a name in campaigns/")
    cp.add_argument("--out", "-o", required=True, help="output folder (run the same command again to resume)")
    cp.add_argument("--workers", "-j", type=int, default=None, help="local worker processes (default: all cores; "
                    "1 runs in this process)")
    cp.add_argument("--scheduler", default=None, help="address of a Dask scheduler (tcp://host:8786) to run on")
    cp.add_argument("--csv", action="store_true", help="also write results.csv")
    cp.add_argument("--retry-failed", action="store_true", help="run the runs recorded as failed again")
    cp.add_argument("--no-figures", action="store_true")
    cp.add_argument("--dry-run", action="store_true", help="validate and count the runs, run nothing")
    cp.add_argument("--force", action="store_true", help="replace a folder that holds anything but this "
                    "campaign whole, and start afresh")
    cp.add_argument("--quiet", "-q", action="store_true", help="no progress bar")
    cp.set_defaults(func=cmd_campaign)

    cr = sub.add_parser("campaign-report", help="rebuild a campaign folder's figures and summary.html from its "
                                               "rows (nothing is run)")
    cr.add_argument("folder", help="a campaign's output folder (finished, or partial)")
    cr.set_defaults(func=cmd_campaign_report)

    s = sub.add_parser("scenarios", help="list the shipped scenarios")
    s.set_defaults(func=cmd_scenarios)
    c = sub.add_parser("controllers", help="list the controllers")
    c.add_argument("--params", default=None, metavar="NAME", help="list one controller's parameters")
    c.set_defaults(func=cmd_controllers)
    v = sub.add_parser("vehicle", help="print a vehicle preset's parameters and derived quantities")
    v.add_argument("--preset", default="ddev-midsize")
    v.add_argument("--surface", default="dry", help="dry, wet, snow or ice")
    v.add_argument("--layout", default="front-and-rear-steer", help="front-and-rear-steer or front-steer-only")
    v.set_defaults(func=cmd_vehicle)

    rb = sub.add_parser("robustness", help="Section 3.3's check of each mode's LQR-MPC design")
    rb.add_argument("--speeds", default="10,20,30", help="design speeds, m/s, comma separated")
    rb.add_argument("--mu", type=float, default=None, help="road friction (default: the surface's)")
    rb.add_argument("--preset", default="ddev-midsize")
    rb.add_argument("--surface", default="dry")
    rb.add_argument("--json", default=None, help="also write the rows to this JSON file")
    rb.set_defaults(func=cmd_robustness)

    md = sub.add_parser("modes", help="each typical mode held on a left turn: controllers side by side")
    md.add_argument("--out", "-o", required=True, help="output folder (modes.md, modes.json)")
    md.add_argument("--controllers", default="oracle,mpc,passive", help="comma separated controller names")
    md.add_argument("--speed", type=_positive("--speed", 5.0, 60.0), default=20.0, help="m/s")
    md.add_argument("--steer-deg", type=_positive("--steer-deg", 0.0, 10.0), default=1.5,
                    help="road-wheel step, degrees")
    md.add_argument("--onset", type=_positive("--onset", 0.5, 100.0), default=2.0, help="mode onset, s")
    md.add_argument("--duration", type=_positive("--duration", 1.0, 200.0), default=6.0, help="s")
    md.add_argument("--force", action="store_true", help="replace a used output folder whole")
    md.add_argument("--quiet", "-q", action="store_true")
    md.set_defaults(func=cmd_modes)

    ms = sub.add_parser("modeset", help="measure the typical operating mode set and derive the recognizer")
    ms.add_argument("--out", "-o", required=True, help="mode set JSON file (the .fis is written beside it)")
    ms.add_argument("--features", choices=("residual", "tracking"), default="residual",
                    help="feature set: the actuator residuals' fault-type coordinates (mmftcs-fuzzy) or the "
                         "paper's tracking errors (mmftcs-fuzzy-tracking)")
    ms.add_argument("--controller", default=None,
                    help="calibration controller (default: oracle for residual, mpc for tracking)")
    ms.add_argument("--speed", type=_positive("--speed", 5.0, 60.0), default=20.0, help="m/s")
    ms.add_argument("--steer-deg", type=_positive("--steer-deg", 0.1, 10.0), default=1.5)
    ms.add_argument("--quiet", "-q", action="store_true")
    ms.set_defaults(func=cmd_modeset)

    rc = sub.add_parser("recognition", help="recognition accuracy and confusion matrix, each mode held")
    rc.add_argument("--out", "-o", required=True, help="output folder (recognition.md, recognition.json)")
    rc.add_argument("--modeset", default=None, help="mode set JSON (default: the shipped one of --features)")
    rc.add_argument("--features", choices=("residual", "tracking"), default=None,
                    help="feature set (default: the mode set file's, or residual)")
    rc.add_argument("--controller", default=None,
                    help="controller in the loop (default: oracle for residual, mpc for tracking)")
    rc.add_argument("--speed", type=_positive("--speed", 5.0, 60.0), default=20.0)
    rc.add_argument("--steer-deg", type=_positive("--steer-deg", 0.1, 10.0), default=1.5)
    rc.add_argument("--settle", type=_positive("--settle", 0.0, 3.0), default=0.5, help="s after the switch")
    rc.add_argument("--force", action="store_true", help="replace a used output folder whole")
    rc.add_argument("--quiet", "-q", action="store_true")
    rc.set_defaults(func=cmd_recognition)

    ex = sub.add_parser("export-fmu", help="write an FMI 2.0 co-simulation FMU of a controller or the plant")
    ex.add_argument("--controller", "-c", default=None, help="controller name (see 'mmftc controllers')")
    ex.add_argument("--plant", action="store_true", help="the 8DOF plant instead of a controller")
    ex.add_argument("--set", action="append", default=[], metavar="PARAM=VALUE",
                    help="a controller parameter's value in the FMU (repeatable)")
    ex.add_argument("--preset", default="ddev-midsize", help="vehicle preset")
    ex.add_argument("--surface", default="dry", help="dry, wet, snow or ice")
    ex.add_argument("--Ts", type=_positive("--Ts", 0.001, 1.0), default=0.05, help="controller period, s")
    ex.add_argument("--initial-speed", type=_positive("--initial-speed", 0.1, 80.0), default=20.0,
                    help="--plant: the initial speed parameter's start value, m/s")
    ex.add_argument("--out", "-o", required=True, help="the FMU file to write (.fmu)")
    ex.add_argument("--force", action="store_true", help="replace an existing --out file")
    ex.set_defaults(func=cmd_export_fmu)
    return p


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault("MPLBACKEND", "Agg")
    parser = build_parser()
    args = parser.parse_args(argv)
    old_term = None
    try:
        old_term = signal.signal(signal.SIGTERM, _on_sigterm)     # SIGTERM: the same clean stop as Ctrl-C
    except ValueError:    # not the main thread
        pass
    try:
        return args.func(args)
    except UserInputError as e:
        print(f"mmftc: error: {e}", file=sys.stderr)
        return EXIT_USER_ERROR
    except Terminated:
        print("mmftc: terminated (SIGTERM)", file=sys.stderr)
        return EXIT_TERMINATED
    except KeyboardInterrupt:
        print("mmftc: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:   # output piped into e.g. `head`: stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    finally:
        if old_term is not None:
            signal.signal(signal.SIGTERM, old_term)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
