"""``recallgrid datasets``: list, get, build, download, publish, verify and export the expert
datasets."""

from __future__ import annotations

import argparse

from benchmark.cli.console import console
from benchmark.cli.parsing import (
    Parser,
    fail,
    int_range,
    new_file,
    one_line,
    run_reporting,
    suggest,
)
from benchmark.datasets.builder import build
from benchmark.datasets.cards import write_cards
from benchmark.datasets.exports import export_mcap, export_minari
from benchmark.datasets.mirror import NO_MIRROR, download, get, publish, resolve_base_url
from benchmark.datasets.spec import (
    CACHE_ENV,
    CHUNK_EPISODES,
    DATASET_IDS,
    DEFAULT_EPISODES,
    STORAGE,
    URL_ENV,
    DatasetError,
    dataset_dir,
    parse_id,
    resolve_ids,
)
from benchmark.datasets.store import read_metadata
from benchmark.datasets.verifier import verify
from benchmark.envs.registration import env_id
from benchmark.executor import BACKENDS
from benchmark.executor import ENV_VAR as EXECUTOR_ENV


def _status(dataset_id: str, cache_dir: str | None) -> tuple[str, str, str]:
    folder = dataset_dir(dataset_id, cache_dir)
    if not (folder / "metadata.json").is_file():
        return "absent", "–", "–"
    try:
        m = read_metadata(folder)
    except DatasetError:
        return "broken", "–", "–"
    if m.get("storage") != STORAGE:
        return "old layout: rebuild", "–", "–"
    return "cached", f"{m['total_episodes']:,}", f"{m['total_steps']:,}"


def _mirror_argument(parser: argparse.ArgumentParser, without: str) -> None:
    parser.add_argument(
        "--from",
        "--base-url",
        dest="base_url",
        default=None,
        help=f"mirror URL or hf://datasets/ORG/NAME (default: ${URL_ENV}; {without})",
    )


def _parser() -> argparse.ArgumentParser:
    p = Parser(
        prog="recallgrid datasets", description="Expert demonstration datasets of RecallGrid."
    )
    p.add_argument(
        "--cache", default=None, help=f"cache root (default: ${CACHE_ENV} or user cache)"
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="ACTION")
    sub.add_parser("list", help="list the datasets and whether they are in the cache")
    b = sub.add_parser("build", help="build datasets into the cache (deterministic)")
    b.add_argument("id", help="a dataset id or 'all'")
    b.add_argument(
        "--episodes",
        type=int_range(1),
        default=DEFAULT_EPISODES,
        help=f"episodes per dataset, >= 1 (default: {DEFAULT_EPISODES:,})",
    )
    b.add_argument(
        "--workers",
        type=int_range(1),
        default=1,
        help="processes (default 1: one builds 1,000 episodes in a fraction of a second, and "
        "starting more costs seconds; worth it for builds of many thousand episodes, each "
        f"worker taking parts of {CHUNK_EPISODES:,})",
    )
    b.add_argument(
        "--executor",
        choices=BACKENDS,
        default=None,
        help=f"where the workers run: local processes or Ray tasks (default: ${EXECUTOR_ENV}, "
        "else local); the files are the same either way",
    )
    b.add_argument(
        "--write-cards",
        action="store_true",
        help="also write metadata.json and README.md into the cards folder (datasets/)",
    )
    b.add_argument("--cards", default=None, help="cards folder (default: the repo's datasets/)")
    g = sub.add_parser(
        "get", help="take datasets from the cache, else a configured mirror, else build them"
    )
    g.add_argument("id", help="a dataset id or 'all'")
    _mirror_argument(g, "none: build locally")
    g.add_argument("--cards", default=None, help="cards folder holding the reference metadata")
    d = sub.add_parser("download", help="download datasets from a mirror into the cache")
    d.add_argument("id", help="a dataset id or 'all'")
    _mirror_argument(d, "there is no default")
    d.add_argument(
        "--retries", type=int_range(0), default=3, help="retries per file, >= 0 (default: 3)"
    )
    d.add_argument("--cards", default=None, help="cards folder holding the reference metadata")
    pb = sub.add_parser("publish", help="write datasets into a mirror folder for a static server")
    pb.add_argument("id", help="a dataset id or 'all'")
    pb.add_argument(
        "--to",
        required=True,
        help="the mirror: a folder (created if absent) or a URI pyarrow.fs opens "
        "(s3://..., gs://..., file://...)",
    )
    pb.add_argument("--cards", default=None, help="cards folder holding the reference metadata")
    v = sub.add_parser("verify", help="recompute checksums and replay every episode")
    v.add_argument("id", help="a dataset id or 'all'")
    v.add_argument("--cards", default=None, help="cards folder holding the reference metadata")
    e = sub.add_parser("export", help="export a dataset to Minari or MCAP")
    e.add_argument("id", help="a dataset id")
    e.add_argument(
        "--format", required=True, choices=("minari", "mcap"), help="export format: minari or mcap"
    )
    e.add_argument(
        "--output",
        type=new_file,
        default=None,
        help="MCAP file, in an existing folder (default: <id as a name>.mcap)",
    )
    e.add_argument(
        "--force",
        action="store_true",
        help="replace an existing export (the MCAP file or the local Minari dataset)",
    )
    return p


def _check_id(name: str, allow_all: bool) -> str | None:
    """What is wrong with a dataset id argument, or None."""
    if name in DATASET_IDS or (allow_all and name == "all"):
        return None
    known = [*DATASET_IDS, "all"] if allow_all else list(DATASET_IDS)
    return (
        f"argument id: unknown dataset {name!r}{suggest(name, known)} "
        f"(expected one of {', '.join(known)})"
    )


def main(argv: list[str]) -> int:
    """``recallgrid datasets list | get | build | download | publish | verify | export``; returns
    the exit code."""
    args = _parser().parse_args(argv)
    prog = f"recallgrid datasets {args.command}"
    problem = _check_id(args.id, args.command != "export") if hasattr(args, "id") else None
    if problem:
        return fail(prog, problem)
    return run_reporting(prog, lambda: _run(args))


def _run(args: argparse.Namespace) -> int:
    from rich.console import Console

    out, err = console, Console(stderr=True)
    if args.command == "list":
        from rich.table import Table

        t = Table("id", "env", "status", "episodes", "steps")
        for did in DATASET_IDS:
            t.add_row(did, env_id(parse_id(did).layout_key), *_status(did, args.cache))
        out.print(t)
        return 0
    if args.command == "build":
        for did in resolve_ids(args.id):
            there = (dataset_dir(did, args.cache) / "metadata.json").is_file()
            path = build(
                did, args.episodes, args.cache, args.workers, progress=True, executor=args.executor
            )
            m = read_metadata(path)
            parts = m["tables"]["steps"]["parts"]
            replaced = " (replacing the build that was there)" if there else ""
            out.print(
                f"built {did}: {m['total_steps']:,} steps in {parts:,} "
                f"part{'s' if parts != 1 else ''} in {path}{replaced}"
            )
            if args.write_cards:
                out.print(f"  card: {write_cards(did, args.cache, args.cards)}")
        return 0
    if args.command == "get":
        for did in resolve_ids(args.id):
            out.print(get(did, args.base_url, args.cache, args.cards, progress=True).message)
        return 0
    if args.command == "download":
        url = resolve_base_url(args.base_url)
        if url is None:
            return fail(f"recallgrid datasets {args.command}", NO_MIRROR)
        missing = []
        for did in resolve_ids(args.id):
            try:
                path = download(
                    did, url, args.cache, args.cards, retries=args.retries, progress=True
                )
            except DatasetError as e:
                if args.id != "all":
                    raise
                missing.append(did)
                err.print(f"[red]missing[/red] {did}: {one_line(str(e))}")
                continue
            out.print(f"downloaded {did} to {path}")
        if missing:
            err.print(
                f"{len(missing)} of {len(DATASET_IDS)} datasets missing from {url}: "
                + ", ".join(missing)
            )
            return 1
        return 0
    if args.command == "publish":
        for did in resolve_ids(args.id):
            publish(did, args.to, args.cache, args.cards, progress=True)
            out.print(f"published {did} to {args.to}")
        return 0
    if args.command == "verify":
        failed = 0
        for did in resolve_ids(args.id):
            rep = verify(did, args.cache, args.cards, progress=True)
            if rep.ok:
                out.print(f"[green]ok[/green] {did}: " + "; ".join(rep.checks))
            else:
                failed += 1
                for p in rep.problems:
                    err.print(f"[red]FAIL[/red] {did}: {p}")
        return 1 if failed else 0
    if args.command == "export":
        did = parse_id(args.id).id
        if args.format == "minari":
            mds = export_minari(did, args.cache, force=args.force, progress=True)
            out.print(f"exported {did} to Minari ({mds.total_episodes} episodes)")
        else:
            target = args.output or did.replace("/", "_") + ".mcap"
            path = export_mcap(did, target, args.cache, force=args.force, progress=True)
            out.print(f"exported {did} to {path}")
        return 0
    raise AssertionError(f"unhandled datasets action {args.command!r}")
