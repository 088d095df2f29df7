"""``recallgrid score``: a submission on the evaluation sets, or several as one job.

Several submissions (``recallgrid score A B C``, or ``--submissions FILE``) share one executor,
so that its workers (a Ray cluster's included) serve them all; each is scored as it would be
alone, into ``OUT/<its short name>/``.
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path
from typing import Any

from benchmark.cli.console import console
from benchmark.cli.parsing import fail, int_range, out_dir, positive_float
from benchmark.maps.layouts import BUILTIN_LAYOUTS, LAYOUT_GROUPS


def episodes_arg(text: str) -> int:
    """An argparse ``type``: a number of maps, 1 to the size of an evaluation set."""
    from benchmark.scoring import EVAL_MAPS  # the scorer is imported only when needed

    return int_range(1, EVAL_MAPS)(text)


def policy_arg(text: str) -> tuple[str, Any]:
    """``key=value``: the value as JSON (numbers, true/false, lists, quoted strings), else as
    the text itself."""
    key, sep, value = text.partition("=")
    if not sep or not key.isidentifier():
        raise argparse.ArgumentTypeError(
            f"expected key=value with a Python name as key, got {text!r}"
        )
    try:
        return key, json.loads(value)
    except ValueError:
        return key, value


def run_name(text: str) -> str:
    """A run name: it becomes file names, so letters, digits and ``. _ + -`` only."""
    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._+-]{0,99}", text):
        raise argparse.ArgumentTypeError(f"expected letters, digits and . _ + -, got {text!r}")
    return text


def spec_problem(spec: str) -> str | None:
    """What is wrong with the form of a submission string (None: nothing seen without loading
    it), so that a job of many fails before it plays any rather than at its n-th."""
    from benchmark.policies.submission import BUILTINS

    if not spec or spec.split() != [spec]:
        return f"expected one submission, got {spec!r}"
    if spec in BUILTINS or Path(spec).is_dir():
        return None
    path = Path(spec)
    if path.name == "config.json" or path.suffix == ".safetensors":
        return None if path.is_file() else f"submission {spec!r}: no file {path}"
    target, sep, factory = spec.rpartition(":")
    if not (sep and target and factory.isidentifier()):
        return (
            f"submission {spec!r}: expected a built-in ({', '.join(BUILTINS)}), "
            "'package.module:factory', 'path/to/file.py:factory' or a checkpoint directory"
        )
    if target.endswith(".py"):
        return None if Path(target).is_file() else f"submission {spec!r}: no file {target}"
    if not all(part.isidentifier() for part in target.split(".")):
        return f"submission {spec!r}: {target!r} is not a module name"
    return None


def read_submissions(path: Path) -> list[str]:
    """The submissions listed in ``path``, one a line (blank lines and ``#`` comments skipped);
    ``ValueError`` naming ``file:line`` for the first that is malformed."""
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise ValueError(f"--submissions {path}: cannot read it ({e})") from None
    specs = []
    for number, line in enumerate(text.splitlines(), 1):
        spec = line.split("#", 1)[0].strip()
        if not spec:
            continue
        problem = spec_problem(spec)
        if problem is not None:
            raise ValueError(f"{path}:{number}: {problem}")
        specs.append(spec)
    if not specs:
        raise ValueError(f"--submissions {path}: lists no submission")
    return specs


def run(args: argparse.Namespace) -> int:
    specs = list(args.policy)
    if args.submissions is not None:
        try:
            specs += read_submissions(args.submissions)
        except ValueError as e:
            return fail("recallgrid score", str(e))
    if not specs:
        return fail(
            "recallgrid score",
            "the following arguments are required: policy (or --submissions FILE)",
        )
    if len(specs) == 1 and args.submissions is None:
        return run_one(args, specs[0])
    return run_many(args, specs)


def _limits(args: argparse.Namespace) -> Any:
    from benchmark.scoring import Limits

    return Limits(
        step_timeout=args.step_timeout,
        episode_timeout=args.episode_timeout,
        memory_mb=args.memory_mb,
    )


def _score_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    """The keyword arguments of ``score`` every submission of this command shares."""
    return dict(
        episodes=args.episodes,
        workers=args.workers,
        limits=_limits(args),
        record=not args.no_record,
        resume=args.resume,
        sandbox=not args.no_sandbox,
        evalset=args.evalset,
        policy_args=dict(args.policy_arg or []) or None,
        author=args.author,
        code_url=args.code_url,
        force=args.force,
    )


def _checked(args: argparse.Namespace) -> str | None:
    """The user error in the flags of any run, or None."""
    if args.resume and args.evalset == "fresh":
        return "--resume: a fresh evaluation set cannot be resumed"
    if args.resume and (args.out is None or args.no_record):
        return "--resume: needs --out and the recordings (no --no-record)"
    return None


def run_one(args: argparse.Namespace, spec: str) -> int:
    from benchmark.scoring import format_table, score

    problem = _checked(args)
    if problem is not None:
        return fail("recallgrid score", problem)
    doc = score(
        spec,
        args.layout,
        out=args.out,
        name=args.name,
        executor=args.executor,
        **_score_kwargs(args),
    )
    console.print(format_table(doc))
    if args.out:
        console.print(f"results in {args.out}/summary.json and {args.out}/episodes.parquet")
    return 0


def job_folders(
    specs: list[str], root: Path | None, force: bool, resume: bool
) -> list[Path | None]:
    """Each submission's folder under ``root`` (named from its short name); ``ValueError`` for
    two that share one, or for one holding a run that this job would overwrite or mix in."""
    from benchmark.policies.submission import display_name

    seen: dict[str, str] = {}
    for spec in specs:
        name = display_name(spec)
        if name in seen:
            raise ValueError(
                f"submissions {seen[name]!r} and {spec!r} would both be scored into "
                f"{name}/: score one of them in another job (with --out and --name)"
            )
        seen[name] = spec
    folders = [None if root is None else root / name for name in seen]
    for folder in folders:
        if folder is not None and not resume:
            parts = sorted((folder / "recordings").glob("*.part*"))
            if (folder / "summary.json").exists() and not force:
                raise ValueError(
                    f"{folder / 'summary.json'}: this folder holds a finished run; pass --force "
                    "to overwrite it, --resume to continue the job, or score into another --out"
                )
            if parts:
                raise ValueError(
                    f"{parts[0]}: an unfinished run is there; pass --resume to continue the "
                    "job, or delete it to start over"
                )
    return folders


def run_many(args: argparse.Namespace, specs: list[str]) -> int:
    """Score every submission of ``specs`` on one shared executor, each into its own folder."""
    from benchmark.cli.parsing import describe, user_errors
    from benchmark.executor import get_executor
    from benchmark.scoring import ResumeError, SandboxUnavailable, format_table, score

    problem = _checked(args)
    if problem is None and args.name is not None:
        problem = "--name names one run; with several submissions each is named from its own"
    for spec in specs:
        problem = problem or spec_problem(spec)
    if problem is not None:
        return fail("recallgrid score", problem)
    try:  # every folder is checked before any submission is played
        folders = job_folders(specs, args.out, args.force, args.resume)
        executor = get_executor(args.workers, args.executor)
    except ValueError as e:
        return fail("recallgrid score", str(e))
    failed = []
    try:
        for i, (spec, folder) in enumerate(zip(specs, folders, strict=True), 1):
            console.print(f"[bold]{i}/{len(specs)}: {spec}[/bold]")
            try:
                doc = score(spec, args.layout, out=folder, executor=executor, **_score_kwargs(args))
            except (SandboxUnavailable, ResumeError):
                raise  # the same for every submission: the job stops
            except user_errors() as e:
                fail("recallgrid score", f"{spec}: {describe(e)}")
                failed.append(spec)
                continue
            console.print(format_table(doc))
            if folder is not None:
                console.print(f"results in {folder}/summary.json and {folder}/episodes.parquet")
    finally:
        executor.close()
    if failed:
        return fail(
            "recallgrid score",
            f"{len(failed)} of {len(specs)} submissions could not be scored: {', '.join(failed)}",
        )
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    s = sub.add_parser(
        "score", help="score a policy (or several, as one job) on the evaluation sets"
    )
    s.add_argument(
        "policy",
        nargs="*",
        help="built-in name, module:factory, file.py:factory or checkpoint dir; several are "
        "one job on one executor, each into --out/<its short name>/",
    )
    s.add_argument(
        "--submissions",
        type=Path,
        default=None,
        metavar="FILE",
        help="a file listing submissions, one a line (# comments), scored as one job with any "
        "given above; paths are relative to the current folder",
    )
    s.add_argument(
        "--layout",
        default="all",
        choices=[*BUILTIN_LAYOUTS, *LAYOUT_GROUPS],
        help="layout to score on (-v1: the calibrated version), 'all' (the -v0 four) or "
        "'all-v1' (default: all)",
    )
    s.add_argument(
        "--out",
        type=out_dir,
        default=None,
        help="folder for summary, episodes, recordings (several submissions: a folder of "
        "one such folder each)",
    )
    s.add_argument(
        "--episodes",
        type=episodes_arg,
        default=None,
        help="first N maps of each set, 1 to the set's size (default: all)",
    )
    s.add_argument(
        "--workers", type=int_range(1), default=None, help="worker processes (default: CPUs)"
    )
    s.add_argument(
        "--executor",
        choices=["local", "ray"],
        default=None,
        help="where map-by-map policies play: local processes or Ray tasks (at $RAY_ADDRESS, "
        "else a Ray started here) (default: $RECALLGRID_EXECUTOR, else local)",
    )
    s.add_argument(
        "--step-timeout", type=positive_float, default=5.0, help="seconds per action (> 0)"
    )
    s.add_argument(
        "--episode-timeout",
        type=positive_float,
        default=120.0,
        help="seconds per episode (> 0)",
    )
    s.add_argument(
        "--memory-mb", type=int_range(1), default=4096, help="policy process memory limit in MB"
    )
    s.add_argument("--no-record", action="store_true", help="write no MCAP/Rerun recordings")
    s.add_argument(
        "--evalset",
        default="public",
        choices=["public", "fresh"],
        help="public: the committed -v0 sets; fresh: maps drawn now from a secret, committed to "
        "in OUT/commitment.json before the first episode and revealed in summary.json after the "
        "last (check with `recallgrid verify OUT`)",
    )
    s.add_argument(
        "--name",
        type=run_name,
        default=None,
        help="the run's name, for its files and leaderboard row (default: from the submission)",
    )
    s.add_argument(
        "--policy-arg",
        type=policy_arg,
        action="append",
        metavar="KEY=VALUE",
        help="a keyword argument for the submission's factory (repeatable; VALUE as JSON or text)",
    )
    s.add_argument("--author", default=None, help="who submits it, recorded in summary.json")
    s.add_argument(
        "--code-url", default=None, help="where its code is published, recorded in summary.json"
    )
    s.add_argument(
        "--force",
        action="store_true",
        help="overwrite a finished run in --out (without it, such a folder is refused; with "
        "several submissions, any of theirs)",
    )
    s.add_argument(
        "--no-sandbox",
        action="store_true",
        help="run the policy without the kernel sandbox: trusted local code only (the summary "
        "says so); needed where user namespaces, Landlock or seccomp are unavailable",
    )
    s.add_argument(
        "--resume",
        action="store_true",
        help="continue a killed run in --out from its recordings (plays only the missing maps)",
    )
    s.set_defaults(fn=run)
