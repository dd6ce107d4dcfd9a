"""Command line: ``fuzzydob run``, ``reproduce`` and the other commands (``fuzzydob --help``).

Exit codes: 0 success, 2 bad arguments (one line, no traceback; found before anything runs: an
``--out`` that cannot be written, or settings a run refuses), 3 a run that diverged or hit a
vanishing control gain (its files are still written), 130 interrupted (nothing written: an output
folder appears only once complete, see :func:`~fuzzydob.front.report.staged`).
"""

from __future__ import annotations

import argparse
import logging
import sys
import warnings
from .._version import __version__
from ..engine.cache import CacheError
from ..simulate import StepWarning

EXIT_USAGE = 2
EXIT_FAILED_RUN = 3


class UsageError(Exception):
    """A bad argument: reported in one line with exit code 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, no usage dump
        raise UsageError(message)


def _positive_float(name: str):
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be a number > 0, got {text!r}") from None
        if not value > 0 or value == float("inf"):
            raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
        return value

    parse.__name__ = name
    return parse


def build_parser() -> argparse.ArgumentParser:
    from ..system.fuzzy import RULE_BASES
    from ..system.dob import ALL_OBSERVERS as OBSERVERS
    from ..paper import KDOT

    p = _Parser(prog="fuzzydob", description="Disturbance-observer-based adaptive fuzzy control (Lv, Baldi, Liu 2019).")
    p.add_argument("--version", action="version", version=f"fuzzydob {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser, metavar="{run,example,study,tune,theory,export,actuators,benchmark,reproduce}")

    def experiment_options(q, config_help):
        """--example N or --config FILE, with --observer and --set (what _experiment reads)."""
        source = q.add_mutually_exclusive_group(required=True)
        source.add_argument("--example", type=int, choices=(1, 2), help="the paper's Example 1 or 2")
        source.add_argument("--config", metavar="FILE", help=config_help)
        q.add_argument("--observer", choices=tuple(OBSERVERS), default=None, help="with --example: the observer (default state-gain)")
        q.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a field (repeatable)")

    def sim_options(q):
        q.add_argument("--t-final", type=_positive_float("t_final"), default=None, metavar="S", help="horizon in seconds (default 30)")
        q.add_argument("--dt", type=_positive_float("dt"), default=None, metavar="S", help="integration step (default 0.001)")
        q.add_argument("--record-dt", type=_positive_float("record_dt"), default=None, metavar="S", help="record interval (default 0.01)")
        q.add_argument("--method", choices=("rk4", "euler", "dopri5"), default=None,
                       help="integrator: fixed-step rk4 (default) or euler, or adaptive dopri5 with event location")
        q.add_argument("--rtol", type=_positive_float("rtol"), default=None, metavar="R", help="dopri5's relative tolerance (default 1e-6)")
        q.add_argument("--atol", type=_positive_float("atol"), default=None, metavar="A", help="dopri5's absolute tolerance (default 1e-9)")
        q.add_argument("--basis", choices=RULE_BASES, default=None, help="fuzzy rule base (default diagonal)")
        q.add_argument("--out", required=True, metavar="DIR", help="output folder")

    r = sub.add_parser("run", help="simulate one closed loop and write its files")
    src = r.add_mutually_exclusive_group(required=True)
    src.add_argument("--example", type=int, choices=(1, 2), help="the paper's Example 1 or 2 (its shipped experiment file)")
    src.add_argument("--config", metavar="FILE", help="an experiment file, or the config.toml of an earlier run")
    r.add_argument("--observer", choices=tuple(OBSERVERS), default=None, help="disturbance observer (default state-gain)")
    r.add_argument("--kdot", choices=KDOT, default=None,
                   help="k_dot of the state-gain observer: exact chain rule (default) or the sliding-mode differentiator")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a field, e.g. --set controller.c1=5 --set observer.kdot.L=20 (repeatable)")
    sim_options(r)

    ex = sub.add_parser("example", help="print the shipped experiment file of Example 1 or 2 (to copy and edit)")
    ex.add_argument("number", type=int, choices=(1, 2))

    st = sub.add_parser("study", help="a sweep or Monte Carlo study: many runs on every core or a Dask cluster")
    st.add_argument("file", nargs="?", metavar="FILE", help="a study file (see docs/studies.md)")
    st.add_argument("--example", type=int, choices=(1, 2), help="without a file: a grid over Example 1 or 2 (with --vary)")
    st.add_argument("--vary", action="append", default=[], metavar="KEY=V1,V2,...",
                    help="without a file: a key and its values, e.g. --vary observer=state-gain,none (repeatable)")
    st.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a fixed override of every run (repeatable)")
    st.add_argument("--out", required=True, metavar="DIR", help="output folder (a folder of the same study is resumed)")
    st.add_argument("--workers", type=int, default=None, metavar="N", help="threads running runs side by side (default: every core)")
    st.add_argument("--scheduler", default=None, metavar="ADDRESS", help="run on the Dask cluster at tcp://HOST:PORT")
    st.add_argument("--chunk", type=int, default=None, metavar="N", help="runs per chunk (default: about 8 chunks per worker, at most 64 runs, on Dask 256)")
    st.add_argument("--restart", action="store_true", help="discard the results of a different study in --out")
    st.add_argument("--quiet", action="store_true", help="a progress line every 10%% instead of a bar")
    st.add_argument("--max-runs", type=int, default=None, metavar="N", help="refuse a design of more runs (default 10^7)")

    tu = sub.add_parser("tune", help="tune gains: meet constraints on metrics with the least objective (docs/tuning.md)")
    tu.add_argument("file", metavar="FILE", help="a tuning file ([tune] table)")
    tu.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a fixed override of every run (repeatable)")
    tu.add_argument("--out", required=True, metavar="DIR", help="output folder (a folder of the same tuning is resumed)")
    tu.add_argument("--workers", type=int, default=None, metavar="N", help="threads running runs side by side (default: every core)")
    tu.add_argument("--scheduler", default=None, metavar="ADDRESS", help="run on the Dask cluster at tcp://HOST:PORT")
    tu.add_argument("--restart", action="store_true", help="discard the results of a different tuning in --out")
    tu.add_argument("--max-runs", type=int, default=None, metavar="N",
                    help="refuse a tuning of more runs, candidates x scenarios x generations (default 10^7)")

    th = sub.add_parser("theory", help="the constants and conditions of Theorems 1 and 2 for a design, against one run")
    experiment_options(th, "an experiment file")
    th.add_argument("--p", type=_positive_float("p"), default=None, metavar="P",
                    help="the level p of (36) (default: the smallest the theorem allows for the run)")
    th.add_argument("--region", default=None, metavar="LO:HI,LO:HI,...",
                    help="the box of plant states the unknown constants are estimated over (default: the run's, widened by 10%%)")
    th.add_argument("--invariance", type=int, default=0, metavar="N",
                    help="also check the invariance of Omega_1 over N initial states drawn inside V1(0) < p (a study)")
    th.add_argument("--vary", action="append", default=[], metavar="KEY=V1,V2,...",
                    help="also Remark 7 on a grid of gains: the bound C of (27) against the achieved |e_f| (repeatable)")
    th.add_argument("--workers", type=int, default=None, metavar="N", help="threads for --invariance and --vary (default: every core)")
    th.add_argument("--out", required=True, metavar="DIR", help="output folder (theory.json, index.html)")

    xp = sub.add_parser("export", help="the loop's controller as standalone C (docs/deployment.md)")
    experiment_options(xp, "an experiment file (a tuned best.toml, say)")
    xp.add_argument("--format", choices=("c", "fmu"), required=True,
                    help="c: a C99 header and source, an example main.c and a Makefile; fmu: an FMI 2.0 co-simulation FMU")
    xp.add_argument("--part", choices=("controller", "plant"), default="controller",
                    help="with --format fmu: the controller (default), or the loop's plant and disturbance")
    xp.add_argument("--sample-time", type=_positive_float("sample_time"), default=None, metavar="S",
                    help="the controller's sample time (default: the file's measurement.sample_time)")
    xp.add_argument("--dt", type=_positive_float("dt"), default=None, metavar="S",
                    help="the step of the controller's states between samples (default: the sample time)")
    xp.add_argument("--method", choices=("rk4", "euler"), default="rk4", help="the method of those steps (default rk4)")
    xp.add_argument("--name", default=None, metavar="NAME", help="the C name (default: the file's stem, or exampleN)")
    xp.add_argument("--out", required=True, metavar="DIR", help="output folder")

    ac = sub.add_parser("actuators", help="Example 1 behind a saturating or dead-zone actuator, with and without "
                                          "the remedies (docs/actuators.md)")
    ac.add_argument("--quick", action="store_true", help="two saturation levels and two remedies only (seconds)")
    ac.add_argument("--out", required=True, metavar="DIR", help="output folder")

    be = sub.add_parser("benchmark", help="every observer on the field's plants, each tuned alike (benchmarks/)")
    be.add_argument("file", metavar="FILE", help="a benchmark file (benchmarks/benchmark.toml)")
    be.add_argument("--quick", action="store_true", help="its [quick] subset (under a minute)")
    be.add_argument("--plant", action="append", default=[], metavar="NAME", help="only this plant (repeatable)")
    be.add_argument("--workers", type=int, default=None, metavar="N", help="threads running runs side by side (default: every core)")
    be.add_argument("--out", required=True, metavar="DIR", help="output folder")

    sub.add_parser("warmup", help="compile what the package compiles once per installation (solvers, the generic "
                   "right-hand side, the built-in kernels): later first runs compile only what is their own")
    rep = sub.add_parser("reproduce", help="both examples with every observer: figures, tables, index.html")
    rep.add_argument("--jobs", type=int, default=None, metavar="N", help="parallel processes (default: every core)")
    sim_options(rep)
    return p


def _simulation_flags(args) -> dict:
    """The simulation settings given on the command line (the others keep their defaults)."""
    given = {"t_final": args.t_final, "dt": args.dt, "record_dt": args.record_dt, "method": args.method,
             "rtol": args.rtol, "atol": args.atol}
    return {k: v for k, v in given.items() if v is not None}


def _cmd_run(args) -> int:
    from ..io import config
    from ..io.examples import example_data
    from ..report.labels import LABELS, Labels
    from .report import OutputError, staged, write_run
    from ..simulate import run

    try:
        if args.config:
            for flag, value in (("--observer", args.observer), ("--kdot", args.kdot)):
                if value is not None:
                    raise UsageError(f"argument {flag}: not allowed with --config (edit the file or use --set)")
            data, example, title = config.read(args.config), None, str(args.config)
        else:
            example = args.example
            data = example_data(example, args.observer, args.kdot)
            title = f"Example {example}, {data['observer'].get('type')}"
        if args.basis is not None:
            data.setdefault("basis", {})["rules"] = args.basis
        data.setdefault("simulation", {}).update(_simulation_flags(args))
        loop, settings = config.from_dict(config.apply_overrides(data, args.set))
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    try:
        with staged(args.out) as folder:  # checked and made before the run; in place once complete
            # on a terminal, what it is doing (a warm run is silent otherwise, in scripts and logs)
            talk = _say if sys.stderr.isatty() else (lambda message: None)
            talk(f"running {title} ({settings.t_final:g} s, {settings.method}) ...")
            try:
                result = run(loop, settings)
            except ValueError as exc:  # refused before it started, e.g. a record too large
                raise UsageError(str(exc)) from None
            talk(f"writing trajectory.csv, metrics.json and the figures into {args.out} ...")
            meta = {"example": example} if example else None
            m = write_run(result, folder, title, LABELS.get(example, Labels()), meta)
    except OutputError as exc:
        raise UsageError(f"--out {exc}") from None
    applied = (f" (applied {m['max_abs_u_applied']:.4g}, saturated for {m['time_saturated']:.4g} s)"
               if "time_saturated" in m else "")  # with an actuator
    print(f"{title}: {result.message}; rms e1 (last {m['window']:g} s) = {m['rms_e1_last10s']:.4g}, "
          f"max |u| = {m['max_abs_u']:.4g}{applied}, switch events = {m['switch_events']}, "
          f"tracking = {'yes' if m['tracking'] else 'no'}; files in {args.out}")
    if not result.ok:
        print(f"fuzzydob: run {result.status.value}: {result.message}", file=sys.stderr)
        return EXIT_FAILED_RUN
    return 0


def _cmd_reproduce(args) -> int:
    from .report import OutputError, RunRefused, reproduce
    from ..simulate import Settings

    if args.jobs is not None and args.jobs < 1:
        raise UsageError(f"argument --jobs: must be >= 1, got {args.jobs}")
    try:
        settings = Settings(**_simulation_flags(args))
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    try:
        rows = reproduce(args.out, settings, basis=args.basis or "diagonal", jobs=args.jobs)
    except OutputError as exc:
        raise UsageError(f"--out {exc}") from None
    except RunRefused as exc:
        raise UsageError(str(exc)) from None
    failed = [f"example {r['example']} {r['observer']}" for r in rows if r["status"] != "ok"]
    if failed:
        print(f"note: runs that did not complete (reported in the table): {', '.join(failed)}", file=sys.stderr)
    return 0


def _max_runs(args) -> dict:
    """``{"max_runs": N}`` when ``--max-runs N`` was given (else the default limit holds)."""
    return {} if args.max_runs is None else {"max_runs": args.max_runs}


def _cmd_study(args) -> int:
    from ..studies import StudyError, load, study
    from ..studies.spec import quick

    if (args.file is None) == (args.example is None):
        raise UsageError("study: give a study FILE, or --example N with --vary KEY=V1,V2,...")
    if args.file is not None and args.vary:
        raise UsageError("argument --vary: not allowed with a study file (vary keys in the file)")
    if args.example is not None and not args.vary:
        raise UsageError("argument --vary: --example needs at least one --vary KEY=V1,V2,...")
    for flag in ("workers", "chunk", "max_runs"):
        value = getattr(args, flag)
        if value is not None and value < 1:
            raise UsageError(f"argument --{flag.replace('_', '-')}: must be >= 1, got {value}")
    try:
        source = quick(args.example, args.vary, args.set) if args.file is None else load(args.file, args.set)
        table = study(source, args.out, workers=args.workers, scheduler=args.scheduler, chunk=args.chunk,
                      restart=args.restart, quiet=args.quiet, **_max_runs(args))
    except StudyError as exc:
        raise UsageError(str(exc)) from None
    except KeyboardInterrupt:
        print(f"fuzzydob: interrupted; the finished chunks are in {args.out}: run the same command to continue",
              file=sys.stderr)
        return 130
    failed = int((table["status"] != "ok").sum())
    if failed:
        print(f"note: {failed} run(s) did not complete (their status is in the table)", file=sys.stderr)
    kept = ", signals.zarr" if source.keep else ""
    print(f"{len(table)} runs; files in {args.out}: runs.csv, runs.parquet{kept}, index.html")
    return 0


def _cmd_tune(args) -> int:
    from ..studies import StudyError
    from ..tuning import load, tune

    for flag in ("workers", "max_runs"):
        value = getattr(args, flag)
        if value is not None and value < 1:
            raise UsageError(f"argument --{flag.replace('_', '-')}: must be >= 1, got {value}")
    try:
        limit = _max_runs(args)
        res = tune(load(args.file, args.set, **limit), args.out, workers=args.workers, scheduler=args.scheduler,
                   restart=args.restart, **limit)
    except StudyError as exc:
        raise UsageError(str(exc)) from None
    except KeyboardInterrupt:
        print(f"fuzzydob: interrupted; the finished runs are in {args.out}: run the same command to continue", file=sys.stderr)
        return 130
    gains = ", ".join(f"{k} = {v:.6g}" for k, v in res.gains.items())
    if not res.feasible:
        print(f"fuzzydob: no candidate met the constraints; the least violating ({gains}) is in {args.out}/best.toml",
              file=sys.stderr)
        return EXIT_FAILED_RUN
    print(f"tuned: {gains}; files in {args.out}: best.toml (fuzzydob run --config), history.parquet, index.html")
    return 0


def _cmd_theory(args) -> int:
    from ..studies import StudyError
    from ..io import config
    from .. import theory
    from .report import OutputError, staged
    from ..simulate import run

    try:
        data, _ = _experiment(args)
        loop, settings = config.from_dict(config.apply_overrides(data, args.set))
        theory.check_feedback(loop)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    if args.invariance < 0:
        raise UsageError(f"argument --invariance: must be >= 0, got {args.invariance}")
    region = None
    if args.region is not None:
        try:
            region = theory.check_region([[float(v) for v in pair.split(":")] for pair in args.region.split(",")], loop.n)
        except ValueError as exc:
            raise UsageError(f"argument --region: {str(exc).removeprefix('region: ')} (give LO:HI for each of the {loop.n} states)") from None
    try:
        with staged(args.out) as folder:
            _say(f"theory: running the design ({settings.t_final:g} s, {settings.method}) ...")
            result = run(loop, settings)
            _say("theory: estimating W*, eps* and Delta over the run's region, and the theorems' constants ...")
            doc = theory.check(loop, result, p=args.p, region=region)
            if args.invariance:
                _say(f"theory: {args.invariance} runs for the invariance of Omega_1 ...")
                inv = theory.invariance(loop, settings, doc["estimated"]["W_star"], doc["p"], doc["estimated"]["region"],
                                        n_runs=args.invariance, workers=args.workers)
                rows = inv.pop("rows")
                doc["invariance"] = theory.constants._nan_to_none(inv)
                if rows:
                    import pandas as pd

                    pd.DataFrame.from_records(rows).to_csv(folder / "invariance.csv", index=False)
            if args.vary:
                table = theory.remark7(config.to_dict(loop, settings), args.vary, workers=args.workers)
                table.to_csv(folder / "remark7.csv", index=False)
                theory.figure_remark7(table, [v.partition("=")[0].strip() for v in args.vary], folder / "remark7")
            config.dump(folder / "config.toml", loop, settings)
            _say(f"theory: writing theory.json, the figures and index.html into {args.out} ...")
            theory.write(folder, loop, result, doc)
    except OutputError as exc:
        raise UsageError(f"--out {exc}") from None
    except StudyError as exc:
        raise UsageError(str(exc)) from None
    if "invariance" in doc:
        inv = doc["invariance"]
        print(f"invariance of Omega_1: {inv['runs']} runs from V1(0) < p, fraction whose V1 stays <= p: "
              f"{inv['fraction_invariant']}, worst margin {inv['worst_margin']}")
    for line in theory.summary(doc):
        print(line)
    print(f"files in {args.out}: theory.json, index.html")
    return 0


def _experiment(args) -> tuple[dict, str]:
    """The experiment of ``--config FILE`` or ``--example N [--observer O]`` as tables, and a
    name for it (the file's stem, or ``exampleN``)."""
    from pathlib import Path

    from ..io import config
    from ..io.examples import example_data

    if args.config:
        if args.observer is not None:
            raise UsageError("argument --observer: not allowed with --config (edit the file or use --set)")
        return config.read(args.config), Path(args.config).stem
    return example_data(args.example, args.observer), f"example{args.example}"


def _cmd_export(args) -> int:
    from ..export import c as export_c
    from ..io import config
    from .report import OutputError, staged

    try:
        data, stem = _experiment(args)
        loop, _ = config.from_dict(config.apply_overrides(data, args.set))
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    T = args.sample_time if args.sample_time is not None else (loop.measurement.sample_time if loop.measurement else None)
    if T is None:
        raise UsageError("argument --sample-time: the experiment has no measurement.sample_time; give the controller's")
    name = export_c.c_name(args.name or stem)
    if args.part != "controller" and args.format != "fmu":
        raise UsageError("argument --part: only with --format fmu")
    try:
        files = export_c.render(loop, name, T, args.dt, args.method)  # everything checked before a file is written
        if args.format == "fmu":
            from ..export import fmu

            fmu.check_buildable(loop, args.part)
    except export_c.ExportError as exc:
        raise UsageError(str(exc)) from None
    try:
        with staged(args.out) as folder:
            if args.format == "c":
                for file, text in files.items():
                    (folder / file).write_text(text)
            else:
                fmu.build(loop, folder, name, T, args.dt, args.method, part=args.part)
    except OutputError as exc:
        raise UsageError(f"--out {exc}") from None
    except export_c.ExportError as exc:
        raise UsageError(str(exc)) from None
    if args.format == "c":
        print(f"wrote {args.out}: {', '.join(files)} (make -C {args.out} builds the example main)")
    else:
        print(f"wrote {args.out}/{name}.fmu: FMI 2.0 co-simulation, {args.part}, sample time {T:g} s")
    return 0


def _cmd_actuators(args) -> int:
    from ..studies import actuators
    from .report import OutputError, staged

    try:
        with staged(args.out) as folder:
            rows = actuators.write(folder, quick=args.quick, say=_say)
    except OutputError as exc:
        raise UsageError(f"--out {exc}") from None
    import pandas as pd

    for line in actuators.verdict(pd.DataFrame.from_records(rows)):
        print(line.removeprefix("- "))
    print(f"{len(rows)} runs; files in {args.out}: actuators.csv, actuators.md, actuators.png, cases/*.toml")
    return 0


def _cmd_benchmark(args) -> int:
    from ..studies import StudyError
    from ..tuning import benchmark
    from .report import OutputError, staged

    if args.workers is not None and args.workers < 1:
        raise UsageError(f"argument --workers: must be >= 1, got {args.workers}")
    try:
        spec = benchmark.load(args.file, quick=args.quick, plants=args.plant)
    except (StudyError, ValueError) as exc:
        raise UsageError(str(exc)) from None
    try:
        with staged(args.out) as folder:
            rows = benchmark.run(spec, folder, workers=args.workers, say=_say)
            board = benchmark.write(folder, rows)
    except OutputError as exc:
        raise UsageError(f"--out {exc}") from None
    except StudyError as exc:
        raise UsageError(str(exc)) from None
    print(f"{len(rows)} tunings, {len(board)} rows; files in {args.out}: leaderboard.csv, leaderboard.md, "
          "leaderboard.png, tunings.csv, experiments/, tunings/")
    return 0


def _say(message: str) -> None:
    """A note on what a long command is doing, as ``fuzzydob: ...`` on stderr."""
    print(f"fuzzydob: {message}", file=sys.stderr, flush=True)


class _Stderr(logging.Handler):
    """The engine's notes (``compiling ...``) as ``fuzzydob: ...`` lines on the current stderr."""

    def emit(self, record: logging.LogRecord) -> None:
        print(f"fuzzydob: {record.getMessage()}", file=sys.stderr, flush=True)


def _log_to_stderr() -> None:
    log = logging.getLogger("fuzzydob")
    if not any(isinstance(h, _Stderr) for h in log.handlers):
        log.addHandler(_Stderr())
        log.setLevel(logging.INFO)


def _warning_line(message, category, filename, lineno, file=None, line=None) -> None:
    print(f"fuzzydob: warning: {message}", file=sys.stderr, flush=True)


def main(argv: list[str] | None = None) -> int:
    _log_to_stderr()
    with warnings.catch_warnings():  # the engine's warnings as one line each, once
        warnings.simplefilter("once", StepWarning)
        warnings.showwarning = _warning_line
        return _main(argv)


def _main(argv: list[str] | None) -> int:
    try:
        args = build_parser().parse_args(argv)
        if args.command == "run":
            return _cmd_run(args)
        if args.command == "example":
            from ..paper import experiment_file

            sys.stdout.write(experiment_file(args.number).read_text())
            return 0
        if args.command == "study":
            return _cmd_study(args)
        if args.command == "tune":
            return _cmd_tune(args)
        if args.command == "theory":
            return _cmd_theory(args)
        if args.command == "export":
            return _cmd_export(args)
        if args.command == "actuators":
            return _cmd_actuators(args)
        if args.command == "benchmark":
            return _cmd_benchmark(args)
        if args.command == "warmup":
            from ..engine import generic

            print(f"fuzzydob: the package's compiled code is ready ({generic.build():.1f} s)")
            return 0
        return _cmd_reproduce(args)
    except (UsageError, CacheError) as exc:  # CacheError: no writable folder for the compiled code
        print(f"fuzzydob: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        # a Ctrl-C during numba's compilation leaves half-built LLVM objects whose finalizers fail
        # when the interpreter exits ("Exception ignored in ... __del__"): nothing is left to clean
        # up by then (the output folder is already removed), so their noise is dropped
        sys.unraisablehook = lambda unraisable: None
        print("fuzzydob: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
