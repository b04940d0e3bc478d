"""The `spherebot` command line.

Each subcommand imports what it needs inside its handler, so that `spherebot --help`
and the simulation path do not pay for CasADi or the plotting stack.
"""

from __future__ import annotations

import argparse
import math
import sys

CHECK_TOLERANCE = 1e-12  # worst relative error accepted by `derive --check`


def _version() -> str:
    from cosim import __version__

    return __version__


def _cmd_derive(args: argparse.Namespace) -> int:
    from plant_model import equations
    from plant_model.printing import to_latex, to_text
    from plant_model.verification import compare_symbolically, compare_with_paper

    if not 1 <= args.points <= 1_000_000:
        raise UsageError(f"--points: {args.points} is out of range; allowed: an integer from 1 to 1000000")
    eom = equations()
    render = to_latex if args.latex else to_text
    M, C, G = eom.symbols["M"], eom.symbols["C"], eom.symbols["G"]
    terms = [("M11", M[0, 0]), ("M12", M[0, 1]), ("M21", M[1, 0]), ("M22", M[1, 1]),
             ("C11", C[0]), ("C21", C[1]), ("G11", G[0]), ("G21", G[1])]
    if args.latex:
        print(r"\begin{align*}")
        for name, expr in terms:
            print(f"{name[0]}_{{{name[1:]}}} &= {render(expr)} \\\\")
        print(r"\end{align*}")
    else:
        print("Derived by CasADi from the paper's kinematics (q = (theta, alpha)):")
        for name, expr in terms:
            print(f"  {name} = {render(expr)}")
    if not args.check:
        return 0
    result = compare_with_paper(eom, points=args.points, seed=args.seed)
    symbolic = compare_symbolically(eom)
    different = [name for name, same in symbolic.items() if not same]
    print(f"symbolic comparison with the paper's printed forms: "
          f"{'all 8 terms identical' if not different else 'different: ' + ', '.join(different)}",
          file=sys.stdout if not different else sys.stderr)
    ok = result.worst_overall <= CHECK_TOLERANCE and not different
    detail = ", ".join(f"{k} {v:.3e}" for k, v in result.worst.items())
    stream = sys.stdout if ok else sys.stderr
    print(f"check against the paper's printed M, C, G at {result.points} random states and parameter sets: "
          f"worst relative error {result.worst_overall:.3e} ({detail}); tolerance {CHECK_TOLERANCE:g}: "
          f"{'OK' if ok else 'MISMATCH'}", file=stream)
    return 0 if ok else 1


class UsageError(Exception):
    """A command-line or input problem: one line on stderr, exit status 2."""


def _cmd_build_fmu(args: argparse.Namespace) -> int:
    from fmpy import read_model_description

    from fmu import build_fmu, parse_platforms

    from cosim.results import check_output_folder

    try:
        platforms = parse_platforms(args.platforms)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    if args.out is not None:
        check_output_folder(args.out, make=False)
    path = build_fmu(args.out, rebuild=args.rebuild, platforms=platforms, fmi_version=args.fmi_version)
    md = read_model_description(path)
    interfaces = [name for name, present in (("ModelExchange", md.modelExchange), ("CoSimulation", md.coSimulation))
                  if present]
    print(f"{path}\n  FMI version {md.fmiVersion}\n  GUID {md.guid}\n  interfaces {', '.join(interfaces)}\n"
          f"  platforms {', '.join(platforms)}")
    return 0


def _parse_sets(text: str) -> tuple[int, int]:
    try:
        n_a, n_b = (int(v) for v in text.lower().split("x"))
        if not (1 <= n_a <= 50 and 1 <= n_b <= 50):
            raise ValueError
    except ValueError:
        raise UsageError(f"--sets: {text!r} is not a network shape; allowed: IxJ with I and J from 1 to 50, e.g. "
                         "3x3") from None
    return n_a, n_b


def _cmd_build_controller_fmu(args: argparse.Namespace) -> int:
    from fmpy import read_model_description

    from fmu import build_fmu, parse_platforms
    from fmu.controller_model import controller_model

    from cosim.results import check_output_folder

    try:
        platforms = parse_platforms(args.platforms)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    if args.out is not None:
        check_output_folder(args.out, make=False)
    model = controller_model(*_parse_sets(args.sets))
    path = build_fmu(args.out, rebuild=args.rebuild, platforms=platforms, fmi_version=args.fmi_version, model=model)
    md = read_model_description(path)
    print(f"{path}\n  FMI version {md.fmiVersion}\n  GUID {md.guid}\n  interfaces CoSimulation\n"
          f"  platforms {', '.join(platforms)}\n  inputs reference, omega_measured; outputs tau, tau_c, tau_n, error, "
          "error_rate; sampled at each doStep's start, held from its end")
    return 0


def _cmd_validate(args: argparse.Namespace) -> int:
    import zipfile
    from pathlib import Path

    from fmpy.validation import validate_fmu

    path = Path(args.path)
    if not path.is_file():
        raise UsageError(f"{path}: no such FMU file")
    if not zipfile.is_zipfile(path):
        raise UsageError(f"{path}: not an FMU (not a zip archive)")
    try:
        problems = list(validate_fmu(str(path)))
    except Exception as exc:  # FMPy's validator raises on some damaged archives: that is a finding, not ours
        problems = [f"FMPy's validator could not read it ({type(exc).__name__}: {exc})"]
    broken, driven = _master_answer(path)
    problems += broken
    for problem in problems:
        print(f"{path}: {problem}", file=sys.stderr)
    print(f"{path}: {len(problems)} problem{'s' if len(problems) != 1 else ''} found; {driven}")
    return 1 if problems else 0


def _master_answer(path) -> tuple[list[str], str]:
    """(problems, what spherebot's master makes of it): the FMU loaded and instantiated as `simulate --fmu` (or,
    a controller FMU, as `--controller-fmu`) would. A damaged archive or binary, or one that refuses its own GUID,
    is a problem; another FMI version or another model is a valid FMU this master does not drive."""
    import re
    import zipfile

    from cosim.errors import FMUError, FMUNotDriven

    with zipfile.ZipFile(path) as archive:
        try:
            head = archive.open("modelDescription.xml").read(4096).decode("utf-8", "replace")
        except (KeyError, zipfile.BadZipFile, OSError, RuntimeError) as exc:
            return [f"no readable modelDescription.xml ({type(exc).__name__})"], "spherebot's master cannot load it"
    shape = re.search(r'modelName\s*=\s*"FNNController(?:_(\d+)x(\d+))?"', head)
    option = "--controller-fmu" if shape else "--fmu"
    try:
        if shape:
            from controller import ControllerConfig
            from cosim.controller_fmu import ControllerFMU

            try:
                config = ControllerConfig(n_error_sets=int(shape.group(1) or 3),
                                          n_error_rate_sets=int(shape.group(2) or 3))
            except ValueError as exc:
                return [], f"spherebot's master does not drive it: its name gives a network shape it cannot build ({exc})"
            ControllerFMU(path, config).close()
        else:
            from cosim.plant_fmu import PlantFMU

            PlantFMU(path, "cs").close()
    except FMUNotDriven as exc:
        return [], f"spherebot's master does not drive it: {str(exc).split(': ', 1)[-1]}"
    except FMUError as exc:
        reason = str(exc).split(": ", 1)[-1]
        return [f"spherebot simulate {option} refuses it: {reason}"], "spherebot's master cannot use it"
    return [], f"spherebot simulate {option} drives it"


EXIT_INTERRUPTED = 130


class _StopFlag:
    """Turns SIGINT/SIGTERM into a request the master polls, so the rows so far are written."""

    def __init__(self):
        self.signal = None

    def __call__(self) -> bool:
        return self.signal is not None

    def install(self):
        import signal

        def handler(signum, frame):
            self.signal = signum

        self._previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
        return self

    def restore(self):
        import signal

        for s, h in self._previous.items():
            signal.signal(s, h)


def _resolve_fmu(path):
    from fmu import build_fmu

    return path if path is not None else build_fmu()


def _cmd_export_system(args: argparse.Namespace) -> int:
    from controller import CONTROLLER_KINDS
    from cosim.apps.export_system import SCENARIO_FILE, SYSTEM_FILE, export_system
    from cosim.controller_fmu import check_controller_description
    from cosim.plant_fmu import check_fmu
    from cosim.scenario import load_scenario
    from fmu import build_fmu
    from fmu.controller_model import controller_model

    if args.controller not in CONTROLLER_KINDS:
        raise UsageError(f"--controller: '{args.controller}' is unknown; allowed: {', '.join(CONTROLLER_KINDS)}")
    scenario = load_scenario(args.scenario)
    config = scenario.controller_config(args.controller)
    plant = args.fmu or build_fmu()
    controller = args.controller_fmu or build_fmu(model=controller_model(config.n_error_sets,
                                                                         config.n_error_rate_sets))
    import shutil

    for path, check in ((plant, None), (controller, lambda md, p: check_controller_description(md, p, config))):
        shutil.rmtree(check_fmu(path, "cs", check=check)[1], ignore_errors=True)
    out = export_system(scenario, args.controller, args.out, plant, controller)
    print(f"{out}: {SYSTEM_FILE}, {SCENARIO_FILE} (reference and damping events), the two FMUs; run it with "
          "libcosim (e.g. cosim run), which couples with a one-step delay: compare with "
          "'spherebot simulate --coupling delayed'")
    return 0


def _cmd_simulate(args: argparse.Namespace) -> int:
    from controller import CONTROLLER_KINDS
    from cosim.master import run
    from cosim.results import check_output_path, write_run
    from cosim.scenario import load_scenario

    from cosim.scenario import MAX_SUBSTEPS

    if args.controller not in CONTROLLER_KINDS:
        raise UsageError(f"--controller: '{args.controller}' is unknown; allowed: {', '.join(CONTROLLER_KINDS)}")
    if args.mode == "cs" and (args.substeps is not None or args.solver is not None):
        raise UsageError(f"--{'substeps' if args.substeps is not None else 'solver'}: means nothing with --mode cs "
                         "(the FMU's own solver steps; set [plant] solver_step); allowed: with --mode me")
    if args.substeps is not None and not 1 <= args.substeps <= MAX_SUBSTEPS:
        raise UsageError(f"--substeps: {args.substeps} is out of range; allowed: an integer from 1 to {MAX_SUBSTEPS}")
    if args.solver == "cvode" and args.substeps is not None:
        raise UsageError("--substeps: means nothing with --solver cvode (CVode chooses its steps); allowed: with rk4")
    if args.log_parameters and (args.compiled_controller or args.controller_fmu):
        raise UsageError("--log-parameters: a compiled controller keeps the FNN's parameters in C; allowed: without "
                         "--compiled-controller and --controller-fmu")
    if args.compiled_controller and args.controller_fmu:
        raise UsageError("--compiled-controller: means nothing with --controller-fmu (the FMU is compiled); allowed: "
                         "one of them")
    if args.log_parameters and not args.controller.endswith("-fnn"):
        raise UsageError(f"--log-parameters: {args.controller} has no FNN whose parameters could be logged; allowed: "
                         "with pd-fnn or pid-fnn")
    args.substeps = 1 if args.substeps is None else args.substeps
    args.solver = "rk4" if args.solver is None else args.solver
    from pathlib import Path

    inputs = [args.scenario if Path(args.scenario).exists() else None, args.fmu, args.controller_fmu]
    out = check_output_path(args.out, inputs)
    scenario = load_scenario(args.scenario)
    if args.seeds is not None:
        return _simulate_seeds(args, scenario, out)
    fmu_path = _resolve_fmu(args.fmu)
    stop = _StopFlag().install()
    try:
        result = run(scenario, args.controller, fmu_path, args.mode, substeps=args.substeps, solver=args.solver,
                     log_parameters=args.log_parameters, stop_requested=stop,
                     compiled_controller=args.compiled_controller, controller_fmu=args.controller_fmu,
                     coupling=args.coupling)
    finally:
        stop.restore()
    write_run(out, result, fmu_path)
    if result.failed:
        print(f"spherebot: error: {result.message}; the {len(result.rows)} rows so far are in {out}, "
              "flagged in its sidecar", file=sys.stderr)
        return 1
    if result.diverged:
        print(f"spherebot: error: {result.message}; the {len(result.rows)} rows so far are in {out}, "
              "flagged in its sidecar", file=sys.stderr)
        return 1
    if result.interrupted:
        print(f"spherebot: {result.message}; the {len(result.rows)} rows so far are in {out}, marked incomplete",
              file=sys.stderr)
        return EXIT_INTERRUPTED
    print(f"{out}: {len(result.rows)} rows, {scenario.name} with {args.controller} ({args.mode}), "
          f"{result.wall_time:.2f} s")
    return 0


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from cosim.apps.reproduce import reproduce

    from cosim.apps.reproduce import PROFILES

    if args.profile not in PROFILES:
        raise UsageError(f"--profile: '{args.profile}' is unknown; allowed: {', '.join(PROFILES)}")
    if not 2 <= args.noise_seeds <= 10_000:
        raise UsageError(f"--noise-seeds: {args.noise_seeds} is out of range; allowed: an integer from 2 to 10000")
    fmu_path = _resolve_fmu(args.fmu)
    stop = _StopFlag().install()  # Ctrl-C or SIGTERM: the interrupted run's rows are written, then exit 130
    try:
        outcome = reproduce(args.out, fmu_path, args.mode, profile=args.profile, noise_study=args.noise_study,
                            noise_seeds=args.noise_seeds, stop_requested=stop)
    finally:
        stop.restore()
    claims = outcome["claims"]
    held = sum(c["reproduced"] for c in claims)
    print(f"{args.out}: 8 runs, {args.noise_seeds} noise seeds x 2, metrics.csv, report.md (profile {args.profile}); "
          f"{held} of {len(claims)} claims of the paper reproduced")
    for c in claims:
        print(f"  [{'yes' if c['reproduced'] else ' no'}] {c['claim']}")
    return 0


def _cmd_study(args: argparse.Namespace) -> int:
    if args.what == "noise":
        return _study_noise(args)
    if args.seeds is not None or args.workers is not None:
        raise UsageError("--seeds and --workers belong to 'study noise'; 'study learning-rate' takes --rates")
    from cosim.apps.studies import STUDY_COLUMNS, learning_rate_study
    from cosim.results import atomic_write, check_output_path, csv_bytes
    from cosim.scenario import load_scenario

    out = check_output_path(args.out, [args.scenario, args.fmu], sidecar=False) if args.out else None
    rates_text = args.rates or DEFAULT_RATES
    try:
        rates = [float(r) for r in rates_text.split(",")]
    except ValueError:
        raise UsageError(f"--rates: '{rates_text}' is not a comma-separated list of numbers") from None
    if not all(math.isfinite(r) and r > 0 for r in rates):
        raise UsageError(f"--rates: '{rates_text}' has values that are not > 0")
    rows = learning_rate_study(load_scenario(args.scenario or "nominal"), _resolve_fmu(args.fmu), rates)
    print("| " + " | ".join(STUDY_COLUMNS) + " |")
    print("|" + " --- |" * len(STUDY_COLUMNS))
    for row in rows:
        print("| " + " | ".join(f"{v:.4g}" if isinstance(v, float) else str(v) for v in row) + " |")
    if out:
        atomic_write(out, csv_bytes(STUDY_COLUMNS, [(r[0], r[1], *r[2:]) for r in rows]).replace(b"'", b""))
    return 0


DEFAULT_RATES = "0.1,0.3,1,3,10,30,100,200,500"


def _study_noise(args: argparse.Namespace) -> int:
    """The noise study: every reading x derivative x learning law, PID beside PID + FNN, N seeds each."""
    from pathlib import Path

    from cosim.apps.noise_study import noise_study, write_noise_study
    from cosim.scenario import load_scenario

    if args.rates is not None:
        raise UsageError("--rates belongs to 'study learning-rate'")
    seeds = 32 if args.seeds is None else args.seeds
    if not 2 <= seeds <= 10_000:
        raise UsageError(f"--seeds: {seeds} is out of range; allowed: an integer from 2 to 10000 (32 or more "
                         "for the report's verdict)")
    if args.workers is not None and not 1 <= args.workers <= 64:
        raise UsageError(f"--workers: {args.workers} is out of range; allowed: 1 to 64")
    from cosim.results import check_output_folder

    out = Path(args.out or "noise-study")
    check_output_folder(out, make=False)
    scenario = load_scenario(args.scenario or "noisy")
    if scenario.snr_db is None:
        raise UsageError(f"--scenario: {scenario.source} has no [noise] snr_db; the noise study needs one")
    fmu_path = _resolve_fmu(args.fmu)
    check_output_folder(out)
    progress = (lambda message: print(f"spherebot: {message}", file=sys.stderr, flush=True))
    study = noise_study(fmu_path, seeds, scenario, progress=progress, workers=args.workers)
    written = write_noise_study(study, out)
    held = [c for c in study["cells"] if c["comparison"]["holds"]]
    print(f"{out}: {len(study['rows'])} rows in {written['csv'].name}, {written['figure'].name}, "
          f"{written['report'].name}; the claim holds in {len(held)} of {len(study['cells'])} cells")
    for c in held:
        print(f"  holds: {c['reading']} noise, {c['derivative']} derivative, {c['learning']} learning")
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    from pathlib import Path

    from cosim.apps.sweep import load_study, run_study

    import importlib.util

    if importlib.util.find_spec("distributed") is None or importlib.util.find_spec("pyarrow") is None:
        raise UsageError("sweep needs Dask and pyarrow, the 'sweep' extra: pip install 'spherebot-cosim[sweep]'")
    if args.workers is not None and not 1 <= args.workers <= 256:
        raise UsageError(f"--workers: {args.workers} is out of range; allowed: an integer from 1 to 256")
    if args.workers is not None and args.scheduler:
        raise UsageError("--workers: means nothing with --scheduler (the cluster has its own workers)")
    study = load_study(args.study)
    from cosim.results import check_output_folder

    out = check_output_folder(Path(args.out) if args.out else Path(args.study).with_suffix(""), make=False)
    fmu_path = _resolve_fmu(args.fmu)
    if args.chunk is not None and not 1 <= args.chunk <= 1024:
        raise UsageError(f"--chunk: {args.chunk} is out of range; allowed: 1 to 1024 cases per lockstep batch")
    from cosim.apps.cluster import security_from

    security = security_from(args.tls_ca_file, args.tls_cert, args.tls_key)
    outcome = run_study(study, fmu_path, out, scheduler=args.scheduler, workers=args.workers,
                        save_runs=args.save_runs, chunk=args.chunk, security=security)
    print(f"{out}: {outcome['done']} of {outcome['cases']} cases in metrics.csv and metrics.parquet"
          + (f", {outcome['figure']}" if outcome["figure"] else "")
          + (f"; {outcome['failed']} failed (their rows say why)" if outcome.get("failed") else ""))
    if outcome["interrupted"]:
        print("spherebot: interrupted; run the same command again to resume", file=sys.stderr)
        return EXIT_INTERRUPTED
    return 0


def _cmd_animate(args: argparse.Namespace) -> int:
    from cosim.apps.animate import animate, terminal_progress
    from cosim.results import check_output_path

    out = check_output_path(args.out, [args.run], sidecar=False)
    done = animate(args.run, out, fps=args.fps, speed=args.speed, start=args.start, stop=args.stop,
                   progress=terminal_progress())
    print(f"{done['path']}: {done['frames']} frames, {done['size'][0]} x {done['size'][1]} px")
    return 0


def _cmd_plot(args: argparse.Namespace) -> int:
    from cosim.apps.plot import parse_panels, write_plot
    from cosim.results import check_output_path

    panels = parse_panels(args.what)
    out = check_output_path(args.out, args.runs, sidecar=False)
    print(write_plot(args.runs, out, panels))
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from cosim.apps.bench import run_benchmark

    if args.repeats < 1:
        raise UsageError(f"--repeats: {args.repeats} is out of range; allowed: an integer >= 1")
    if args.sweep_cases < 0:
        raise UsageError(f"--sweep-cases: {args.sweep_cases} is out of range; allowed: an integer >= 0")
    run_benchmark(_resolve_fmu(args.fmu), repeats=args.repeats, sweep_cases=args.sweep_cases)
    return 0


class _Parser(argparse.ArgumentParser):
    """Usage errors as one line on stderr and exit status 2, like every other input error."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


MAX_SEEDS = 10_000  # runs of one `simulate --seeds`, each its own CSV; larger studies are what `sweep` is for


def _parse_seeds(text: str) -> list[int]:
    """'1,2,5' or '0-63' (inclusive) or a mix: the noise seeds of a batch, at most MAX_SEEDS."""
    seeds = []
    try:
        for part in text.split(","):
            if "-" in part.strip()[1:]:
                low, high = part.split("-", 1)
                if int(high) - int(low) + 1 + len(seeds) > MAX_SEEDS:  # refused before a huge list is made
                    raise UsageError(f"--seeds: '{text}' gives more than {MAX_SEEDS} runs; allowed: at most "
                                     f"{MAX_SEEDS} seeds (a larger study: spherebot sweep, with metrics per case)")
                seeds.extend(range(int(low), int(high) + 1))
            else:
                seeds.append(int(part))
    except ValueError:
        raise UsageError(f"--seeds: '{text}' is not allowed; allowed: integers >= 0 like 1,2,5 or 0-63") from None
    if len(seeds) > MAX_SEEDS:
        raise UsageError(f"--seeds: '{text}' gives {len(seeds)} runs; allowed: at most {MAX_SEEDS} seeds (a larger "
                         "study: spherebot sweep, with metrics per case)")
    if not seeds or min(seeds) < 0 or len(set(seeds)) != len(seeds):
        raise UsageError(f"--seeds: '{text}' is not allowed; allowed: distinct integers >= 0 like 1,2,5 or 0-63")
    return seeds


CSV_BYTES_PER_VALUE = 22  # a double's shortest repr and its comma, at most (a sign, 17 digits, '.', 'e-308')


def _check_room(out, scenario, runs: int) -> None:
    """Refuse, before any run, runs whose CSVs cannot fit on the output's disk."""
    import shutil

    need = runs * (scenario.steps + 1) * 14 * CSV_BYTES_PER_VALUE
    free = shutil.disk_usage(out.parent if str(out.parent) else ".").free
    if need > free:
        raise UsageError(f"--seeds: {runs} runs of {scenario.steps + 1} rows need up to {need / 2**30:.1f} GiB, and "
                         f"{out.parent} has {free / 2**30:.1f} GiB free; allowed: fewer seeds or another --out")


def _simulate_seeds(args, scenario, out) -> int:
    """One scenario over several noise seeds, run in lockstep batches (Co-Simulation), each run written as it
    comes (memory for one batch, not all)."""
    import dataclasses

    from cosim.batch import run_batches
    from cosim.results import check_output_path, write_run

    if args.mode != "cs":
        raise UsageError("--seeds runs a lockstep batch, which steps the FMU in Co-Simulation; use --mode cs")
    if args.controller_fmu or args.coupling != "immediate":
        option = "--controller-fmu" if args.controller_fmu else "--coupling"
        raise UsageError(f"{option}: a batch over --seeds steps the compiled controller and couples immediately; "
                         "allowed: one run at a time")
    if args.log_parameters:
        raise UsageError("--seeds does not log the FNN's parameters; run seeds one at a time for that")
    seeds = _parse_seeds(args.seeds)
    from pathlib import Path

    inputs = [args.scenario if Path(args.scenario).exists() else None, args.fmu]
    for seed in seeds:
        check_output_path(out.with_name(f"{out.stem}_seed{seed}{out.suffix}"), inputs)
    _check_room(out, scenario, len(seeds))
    fmu_path = _resolve_fmu(args.fmu)
    results = run_batches([dataclasses.replace(scenario, seed=s) for s in seeds], args.controller, fmu_path)
    failed = 0
    for seed, result in zip(seeds, results):
        target = out.with_name(f"{out.stem}_seed{seed}{out.suffix}")
        write_run(target, result, fmu_path)
        failed += not result.complete
    print(f"{out.with_name(out.stem + '_seed*' + out.suffix)}: {len(seeds)} runs, {scenario.name} with "
          f"{args.controller}, {failed} not complete")
    if failed:
        print(f"spherebot: error: {failed} of {len(seeds)} runs diverged; see their sidecars", file=sys.stderr)
        return 1
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="spherebot",
        description="FMI co-simulation of a spherical rolling robot under adaptive neuro-fuzzy control.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    parser.add_argument("--debug", action="store_true", help="show Python tracebacks on errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True, parser_class=_Parser)

    derive = sub.add_parser("derive", help="print the derived M, C, G; --check compares them with the paper")
    derive.add_argument("--latex", action="store_true", help="print LaTeX instead of plain text")
    derive.add_argument("--check", action="store_true",
                        help="compare with the paper's printed forms; exit 1 on a mismatch")
    derive.add_argument("--points", type=int, default=1000, help="random points for --check (default 1000)")
    derive.add_argument("--seed", type=int, default=0, help="random seed for --check (default 0)")
    derive.set_defaults(handler=_cmd_derive)

    build = sub.add_parser("build-fmu", help="write SphericalRobot.fmu (FMI 2.0, Model Exchange and Co-Simulation)")
    build.add_argument("--out", metavar="DIR", default=".", help="directory to write SphericalRobot.fmu into (default .)")
    build.add_argument("--rebuild", action="store_true", help="rebuild even if the cached FMU is current")
    build.add_argument("--fmi-version", type=int, choices=(2, 3), default=2, help="FMI 2.0 (default) or 3.0")
    build.add_argument("--platforms", default="linux64", metavar="P,Q",
                       help="binaries to carry: linux64,win64,darwin64,aarch64-linux,aarch64-darwin (all but linux64 "
                            "need the 'cross' extra: zig)")
    build.set_defaults(handler=_cmd_build_fmu)

    cbuild = sub.add_parser("build-controller-fmu",
                            help="write FNNController.fmu: the paper's controller as an FMI Co-Simulation FMU")
    cbuild.add_argument("--out", metavar="DIR", default=".", help="directory to write the FMU into (default .)")
    cbuild.add_argument("--rebuild", action="store_true", help="rebuild even if the cached FMU is current")
    cbuild.add_argument("--fmi-version", type=int, choices=(2, 3), default=2, help="FMI 2.0 (default) or 3.0")
    cbuild.add_argument("--platforms", default="linux64", metavar="P,Q",
                        help="binaries to carry, as for build-fmu (default linux64)")
    cbuild.add_argument("--sets", default="3x3", metavar="IxJ",
                        help="membership functions on the error x on its rate (default 3x3, the paper's)")
    cbuild.set_defaults(handler=_cmd_build_controller_fmu)

    export = sub.add_parser("export-system", help="write the closed loop (both FMUs, OspSystemStructure.xml, a "
                                                  "libcosim scenario) for the Open Simulation Platform")
    export.add_argument("--scenario", required=True, metavar="NAME|FILE", help="a scenario without [noise]")
    export.add_argument("--controller", required=True, metavar="KIND", help="pd, pd-fnn, pid or pid-fnn")
    export.add_argument("--out", required=True, metavar="DIR", help="the folder to write (created if needed)")
    export.add_argument("--fmu", metavar="PATH", help="the plant FMU (default: the built-in)")
    export.add_argument("--controller-fmu", metavar="PATH", help="the controller FMU (default: the built-in)")
    export.set_defaults(handler=_cmd_export_system)

    validate = sub.add_parser("validate", help="validate any FMU with FMPy's checks; exit 1 on problems")
    validate.add_argument("path", metavar="PATH", help="the .fmu file")
    validate.set_defaults(handler=_cmd_validate)

    simulate = sub.add_parser("simulate", help="co-simulate one scenario with one controller; write CSV + JSON")
    simulate.add_argument("--scenario", required=True, metavar="NAME|FILE",
                          help="nominal, noisy, damping-steps, or a scenario .toml file")
    simulate.add_argument("--controller", required=True, metavar="KIND", help="pd, pd-fnn, pid or pid-fnn")
    simulate.add_argument("--out", required=True, metavar="FILE.csv", help="the CSV to write (sidecar: FILE.json)")
    simulate.add_argument("--fmu", metavar="PATH", help="the FMU to drive (default: the built-in, built if needed)")
    simulate.add_argument("--mode", choices=("me", "cs"), default="cs",
                          help="cs: the FMU's doStep (default); me: the master integrates")
    simulate.add_argument("--substeps", type=int, metavar="N", help="RK4 steps per sampling period (me; default 1)")
    simulate.add_argument("--solver", choices=("rk4", "cvode"),
                          help="the master's integrator in me mode: fixed-step RK4 or FMPy's CVode (default rk4)")
    simulate.add_argument("--log-parameters", action="store_true", help="add the FNN's parameters as columns")
    simulate.add_argument("--compiled-controller", action="store_true",
                          help="step the controller as C generated from its symbolic definition (same numbers, faster)")
    simulate.add_argument("--controller-fmu", metavar="PATH",
                          help="step this FNNController.fmu (spherebot build-controller-fmu) in place of the Python "
                               "controller (same numbers)")
    simulate.add_argument("--coupling", choices=("immediate", "delayed"), default="immediate",
                          help="immediate: the torque from the sample at t acts over [t, t+h] (default, the paper's "
                               "loop); delayed: over [t+h, t+2h], as a Jacobi master such as libcosim couples FMUs")
    simulate.add_argument("--seeds", metavar="LIST",
                          help="run one batch over these noise seeds (e.g. 0-63 or 1,2,5); writes FILE_seed<N>.csv")
    simulate.set_defaults(handler=_cmd_simulate)

    repro = sub.add_parser("reproduce", help="the paper's eight runs, metrics, figures and report.md")
    repro.add_argument("--out", required=True, metavar="DIR", help="directory for the results (created if needed)")
    repro.add_argument("--fmu", metavar="PATH", help="the FMU to drive (default: the built-in, built if needed)")
    repro.add_argument("--mode", choices=("me", "cs"), default="cs", help="master mode (default cs)")
    repro.add_argument("--profile", default="paper", metavar="NAME",
                       help="a reading of the paper's set-up for all four scenarios: paper (default), actuator-noise")
    repro.add_argument("--noise-seeds", type=int, default=32, metavar="N",
                       help="seeds the noise claim is judged over (default 32)")
    repro.add_argument("--noise-study", action="store_true",
                       help="also run the noise study (every reading and variant, about a minute) into the report")
    repro.set_defaults(handler=_cmd_reproduce)

    study = sub.add_parser("study", help="studies: 'learning-rate' (the default alpha), 'noise' (the noise claim)")
    study.add_argument("what", choices=("learning-rate", "noise"), help="the study to run")
    study.add_argument("--scenario", metavar="NAME|FILE", help="scenario (default: nominal; noise: noisy)")
    study.add_argument("--rates", metavar="A,B,...",
                       help=f"learning-rate: learning rates to try [N.m/s] (default {DEFAULT_RATES})")
    study.add_argument("--seeds", type=int, metavar="N", help="noise: seeds per cell (default 32)")
    study.add_argument("--workers", type=int, metavar="N", help="noise: processes (default: one per core)")
    study.add_argument("--out", metavar="FILE.csv|DIR",
                       help="learning-rate: also write the table as CSV; noise: the folder (default noise-study)")
    study.add_argument("--fmu", metavar="PATH", help="the FMU to drive (default: the built-in)")
    study.set_defaults(handler=_cmd_study)

    sweep = sub.add_parser("sweep", help="a parameter study (grid and Monte-Carlo) on Dask; resumable")
    sweep.add_argument("study", metavar="STUDY.toml", help="the study file (see cosim/sweep.py or the README)")
    sweep.add_argument("--out", metavar="DIR", help="results folder (default: the study file's name without .toml)")
    sweep.add_argument("--scheduler", metavar="ADDRESS", help="an existing Dask scheduler (default: a LocalCluster)")
    sweep.add_argument("--workers", type=int, metavar="N", help="LocalCluster worker processes (default: all cores)")
    sweep.add_argument("--save-runs", action="store_true", help="also write every run's CSV into DIR/runs")
    sweep.add_argument("--chunk", type=int, metavar="N",
                       help="cases per task (default: about four tasks per worker; at most 16 with --save-runs)")
    sweep.add_argument("--tls-ca-file", metavar="PEM", help="with a tls:// scheduler: the CA that signed its certificate")
    sweep.add_argument("--tls-cert", metavar="PEM", help="with a tls:// scheduler: this client's certificate")
    sweep.add_argument("--tls-key", metavar="PEM", help="with a tls:// scheduler: this client's private key")
    sweep.add_argument("--fmu", metavar="PATH", help="the FMU to drive (default: the built-in)")
    sweep.set_defaults(handler=_cmd_sweep)

    anim = sub.add_parser("animate", help="a side view of the robot rolling, from a run's CSV (GIF or MP4)")
    anim.add_argument("run", metavar="RUN.csv", help="a run written by 'spherebot simulate' (its sidecar beside it)")
    anim.add_argument("--out", required=True, metavar="FILE.gif|FILE.mp4", help="the animation to write")
    anim.add_argument("--fps", type=float, default=25.0, metavar="N", help="frames per second (default 25)")
    anim.add_argument("--speed", type=float, default=1.0, metavar="X",
                      help="simulated seconds per second of animation (default 1: real time)")
    anim.add_argument("--from", dest="start", type=float, metavar="T", help="start time [s] (default: the run's)")
    anim.add_argument("--to", dest="stop", type=float, metavar="T", help="end time [s] (default: the run's)")
    anim.set_defaults(handler=_cmd_animate)

    plot = sub.add_parser("plot", help="overlay runs: response, error, torques, FNN parameters")
    plot.add_argument("runs", nargs="+", metavar="RUN.csv", help="runs written by 'spherebot simulate'")
    plot.add_argument("--out", required=True, metavar="FILE.png|.svg|.pdf", help="the figure to write")
    plot.add_argument("--what", default="response,error,torque", metavar="P,Q",
                      help="panels: response, error, torque, fnn (default response,error,torque)")
    plot.set_defaults(handler=_cmd_plot)

    bench = sub.add_parser("bench", help="measure where a paper run's time goes (table with ratios)")
    bench.add_argument("--repeats", type=int, default=5, metavar="N",
                       help="interleaved rounds, the order rotated each round; medians and spread (default 5)")
    bench.add_argument("--fmu", metavar="PATH", help="the FMU to drive (default: the built-in)")
    bench.add_argument("--sweep-cases", type=int, default=0, metavar="N",
                       help="the sweep row with N noisy cases instead of 128, against one batch process of the same "
                            "cases (e.g. 1024; 10000 takes many minutes a round)")
    bench.set_defaults(handler=_cmd_bench)
    return parser


def _terminate_as_interrupt(signum, frame):
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    import signal

    parser = build_parser()
    args = parser.parse_args(argv)
    previous = signal.getsignal(signal.SIGTERM)
    if previous is signal.SIG_DFL:  # SIGTERM as Ctrl-C: exit 130, what is done kept
        signal.signal(signal.SIGTERM, _terminate_as_interrupt)
    try:
        return _dispatch(args)
    finally:
        if previous is signal.SIG_DFL:
            signal.signal(signal.SIGTERM, previous)


def _dispatch(args) -> int:
    if args.debug:
        return args.handler(args)
    from cosim.errors import ConfigurationError, FMIStatusError, RunFailed
    from fmu.errors import BuildError

    try:
        return args.handler(args)
    except (UsageError, ConfigurationError) as exc:
        print(f"spherebot: error: {exc}", file=sys.stderr)
        return 2
    except (BuildError, FMIStatusError, RunFailed) as exc:
        print(f"spherebot: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("spherebot: interrupted; what was finished is kept", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:  # the reader of our output went away (e.g. `| head`): not an error of ours
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except Exception as exc:  # a bug of ours: one line, and the traceback with --debug
        print(f"spherebot: internal error: {type(exc).__name__}: {exc} (run with --debug for the traceback)",
              file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
