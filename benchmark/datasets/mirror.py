"""Getting datasets: from the cache, a mirror over HTTP (resumed with Range requests) or a local
build, always checked against the committed checksums; and publishing a mirror.

A mirror is a flat folder served by any static HTTP server: each part file of a dataset as
``recallgrid-<layout>-<expert>-v<N>-<table>-part-NNNNN.parquet`` (:meth:`DatasetSpec.asset_name`)
and a ``manifest.json`` listing every asset with its dataset, file, bytes and SHA-256.
"""

from __future__ import annotations

import functools
import json
import os
import shutil
import urllib.parse
import urllib.request
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from benchmark.datasets.cards import render_card
from benchmark.datasets.spec import (
    CARDS_DIR,
    DEFAULT_EPISODES,
    MANIFEST,
    STORAGE,
    TABLES,
    URL_ENV,
    DatasetError,
    dataset_dir,
    parse_id,
)
from benchmark.datasets.store import (
    atomic_write,
    file_mode,
    file_sha256,
    replace_folder,
    staging_folder,
    write_text,
)


class ResumingDownloader:
    """A pooch downloader that retries a dropped transfer, resuming it with an HTTP Range.

    A server that ignores the Range (answers 200) is read again from the start.
    """

    def __init__(
        self,
        retries: int = 3,
        timeout: float = 30.0,
        backoff: float = 1.0,
        on_bytes: Callable[[int, int | None], None] | None = None,
    ) -> None:
        self.retries, self.timeout, self.backoff, self.on_bytes = (
            retries,
            timeout,
            backoff,
            on_bytes,
        )
        self.requests_made: list[dict[str, str]] = []  # headers sent, for tests and logs

    def __call__(self, url: str, output_file: Any, pooch: Any, check_only: bool = False) -> Any:
        import time

        import requests

        if check_only:
            return requests.head(url, timeout=self.timeout, allow_redirects=True).ok
        done, total, last_error = 0, None, None
        with open(output_file, "w+b") if isinstance(output_file, str) else output_file as out:
            for attempt in range(self.retries + 1):
                headers = {"Range": f"bytes={done}-"} if done else {}
                self.requests_made.append(headers)
                try:
                    with requests.get(url, headers=headers, stream=True, timeout=self.timeout) as r:
                        r.raise_for_status()
                        if done and r.status_code != 206:
                            out.seek(0)
                            out.truncate()
                            done = 0
                        if total is None or r.status_code == 200:
                            length = r.headers.get("Content-Length")
                            total = done + int(length) if length is not None else None
                        for chunk in r.iter_content(chunk_size=1 << 12):
                            out.write(chunk)
                            done += len(chunk)
                            if self.on_bytes:
                                self.on_bytes(done, total)
                    if total is None or done >= total:
                        return None
                    last_error = OSError(f"connection closed after {done} of {total} bytes")
                except requests.HTTPError:
                    raise
                except requests.RequestException as e:
                    last_error = e
                if attempt < self.retries and self.backoff:
                    time.sleep(self.backoff * (attempt + 1))
        raise requests.ConnectionError(
            f"{url}: transfer failed after {self.retries + 1} attempts: {last_error}"
        )


def _copy_local(url: str, target: Path, sha256: str, what: str) -> None:
    source = Path(urllib.request.url2pathname(urllib.parse.urlparse(url).path))
    try:
        shutil.copyfile(source, target)
    except OSError as e:
        raise DatasetError(f"{what}: cannot copy {source}: {e.strerror or e}") from None
    os.chmod(target, file_mode())
    if file_sha256(target) != sha256:
        target.unlink()
        raise DatasetError(
            f"{what} from {url}: SHA-256 does not match metadata.json ({sha256}); the file was "
            "refused and removed"
        )


def resolve_base_url(explicit: str | None = None) -> str | None:
    """The mirror's URL: ``explicit``, else ``$RECALLGRID_DATASETS_URL``, else None (there is no
    default mirror)."""
    url = explicit or os.environ.get(URL_ENV)
    return url.rstrip("/") if url else None


HF_SCHEME = "hf://datasets/"  # a Hugging Face Hub dataset repo: hf://datasets/ORG/NAME[@REVISION]


def asset_url(base: str, asset: str) -> str:
    """Where a mirror holds an asset: ``<base>/<asset>``, or for a Hugging Face Hub dataset
    repo (``hf://datasets/ORG/NAME[@REVISION]``) the file's ``resolve`` URL at the Hub
    (``$HF_ENDPOINT`` if set), as ``huggingface_hub`` builds it."""
    if not base.startswith(HF_SCHEME):
        return f"{base}/{asset}"
    repo, _, revision = base[len(HF_SCHEME) :].partition("@")
    if repo.count("/") != 1 or not all(repo.split("/")):
        raise DatasetError(f"{base}: expected {HF_SCHEME}ORG/NAME[@REVISION]")
    try:
        from huggingface_hub import hf_hub_url
    except ImportError:
        raise DatasetError(
            f"{base}: a Hugging Face Hub mirror needs huggingface_hub: "
            "pip install 'recallgrid[hub]'"
        ) from None
    endpoint = os.environ.get("HF_ENDPOINT") or None
    return hf_hub_url(
        repo, asset, repo_type="dataset", revision=revision or None, endpoint=endpoint
    )


NO_MIRROR = (
    f"no dataset mirror configured: pass --from URL or set ${URL_ENV} "
    "(or `recallgrid datasets get ID` builds it locally)"
)


def reference_metadata(
    dataset_id: str, cards_dir: str | os.PathLike[str] | None = None
) -> dict[str, Any]:
    """The committed metadata.json of a dataset: what a download must match."""
    spec = parse_id(dataset_id)
    path = Path(cards_dir or CARDS_DIR) / spec.folder / "metadata.json"
    if not path.is_file():
        raise DatasetError(f"{path}: the dataset's reference metadata.json is missing")
    meta = json.loads(path.read_text(encoding="utf-8"))
    if meta.get("storage") != STORAGE:
        raise DatasetError(
            f"{path}: reference metadata of the old single-file layout (no storage "
            f"{STORAGE!r}); regenerate the cards with `recallgrid datasets build ID --write-cards`"
        )
    return meta


def download(
    dataset_id: str,
    base_url: str | None = None,
    cache_dir: str | os.PathLike[str] | None = None,
    cards_dir: str | os.PathLike[str] | None = None,
    retries: int = 3,
    backoff: float = 1.0,
    progress: bool = False,
    downloader: ResumingDownloader | None = None,
) -> Path:
    """Fetch a dataset's files over HTTP into the cache, each checked against the SHA-256 of
    its reference metadata.json; returns the dataset's folder.

    Files are staged in a temporary folder beside the dataset, which replaces the dataset's
    folder whole once all of them match; a failed or corrupt download leaves nothing behind.
    """
    import pooch
    import requests

    spec = parse_id(dataset_id)
    meta = reference_metadata(spec.id, cards_dir)
    url = resolve_base_url(base_url)
    if url is None:
        raise DatasetError(NO_MIRROR)
    folder = dataset_dir(spec.id, cache_dir)
    staging = staging_folder(folder)
    log = pooch.get_logger()
    level = log.level
    log.setLevel("WARNING")  # not a line per part: the bar shows the bytes of each table
    try:
        with _ByteProgress(progress) as bar:
            tasks = {t: bar.add(f"{spec.id} {t}", _table_bytes(meta, t)) for t in TABLES}
            done = dict.fromkeys(TABLES, 0)
            for name, entry in meta["files"].items():
                table = name.split("/")[0]
                dl = downloader or ResumingDownloader(
                    retries=retries,
                    backoff=backoff,
                    on_bytes=functools.partial(_bar_bytes, bar, tasks[table], done[table]),
                )
                asset = asset_url(url, spec.asset_name(name))
                target = staging / name
                target.parent.mkdir(mode=0o777, exist_ok=True)
                if asset.startswith("file://"):  # a mirror on this machine: copied, then checked
                    _copy_local(asset, target, entry["sha256"], f"{name} of {spec.id}")
                    done[table] += entry["bytes"]
                    continue
                try:
                    pooch.retrieve(
                        asset,
                        known_hash=entry["sha256"],
                        fname=target.name,
                        path=target.parent,
                        downloader=dl,
                    )
                except ValueError as e:
                    raise DatasetError(
                        f"{name} of {spec.id} from {asset}: SHA-256 does not match metadata.json "
                        f"({entry['sha256']}); the file was refused and removed. ({e})"
                    ) from e
                except requests.RequestException as e:
                    raise DatasetError(f"{name} of {spec.id}: download failed: {e}") from e
                os.chmod(target, file_mode())  # pooch's temporary files are 0600
                done[table] += entry["bytes"]
        write_text(json.dumps(meta, indent=2) + "\n", staging / "metadata.json")
        write_text(render_card(meta), staging / "README.md")
        replace_folder(staging, folder)
    finally:
        log.setLevel(level)
        shutil.rmtree(staging, ignore_errors=True)
    return folder


def _table_bytes(meta: dict[str, Any], table: str) -> int:
    return sum(e["bytes"] for n, e in meta["files"].items() if n.startswith(f"{table}/"))


@dataclass(frozen=True)
class Got:
    """Where :func:`get` found a dataset: ``source`` is ``cache``, ``mirror`` or ``build``."""

    dataset_id: str
    path: Path
    source: str
    detail: str

    @property
    def message(self) -> str:
        """One line saying what :func:`get` did."""
        return {
            "cache": f"{self.dataset_id}: in the cache at {self.path}",
            "mirror": f"{self.dataset_id}: downloaded from {self.detail} to {self.path}, "
            "checked against metadata.json",
            "build": f"{self.dataset_id}: built locally in {self.path} ({self.detail})",
        }[self.source]


def is_cached(folder: Path) -> bool:
    """A complete dataset of the current layout in ``folder``: metadata.json and part files of
    the sizes it lists."""
    try:
        meta = json.loads((folder / "metadata.json").read_text(encoding="utf-8"))
        return meta["storage"] == STORAGE and all(
            (folder / n).is_file() and (folder / n).stat().st_size == e["bytes"]
            for n, e in meta["files"].items()
        )
    except (OSError, ValueError, KeyError, TypeError):
        return False


def get(
    dataset_id: str,
    base_url: str | None = None,
    cache_dir: str | os.PathLike[str] | None = None,
    cards_dir: str | os.PathLike[str] | None = None,
    progress: bool = False,
) -> Got:
    """The dataset from the cache, else from the configured mirror (``base_url`` or
    ``$RECALLGRID_DATASETS_URL``), else built locally and checked against the content checksums
    of its committed metadata.json. :attr:`Got.message` says which, in one line."""
    from benchmark.datasets.builder import build

    spec = parse_id(dataset_id)
    folder = dataset_dir(spec.id, cache_dir)
    if is_cached(folder):
        return Got(spec.id, folder, "cache", "")
    url = resolve_base_url(base_url)
    if url is not None:
        download(spec.id, url, cache_dir, cards_dir, progress=progress)
        return Got(spec.id, folder, "mirror", url)
    ref = reference_metadata(spec.id, cards_dir)
    build(spec.id, ref.get("total_episodes", DEFAULT_EPISODES), cache_dir, progress=progress)
    meta = json.loads((folder / "metadata.json").read_text(encoding="utf-8"))
    differ = _content_differs(meta, ref)
    if differ:
        more = f" and {len(differ) - 3} more" if len(differ) > 3 else ""
        raise DatasetError(
            f"{spec.id}: the local build in {folder} differs from the committed metadata.json in "
            f"{', '.join(differ[:3])}{more} (content checksum); report it, with "
            "`recallgrid --version`"
        )
    return Got(spec.id, folder, "build", "content checksums equal those of metadata.json")


def _content_differs(meta: dict[str, Any], ref: dict[str, Any]) -> list[str]:
    """The files of ``meta`` whose content checksum differs from (or is absent in) ``ref``."""
    theirs = {n: e["content_sha256"] for n, e in ref["files"].items()}
    ours = {n: e["content_sha256"] for n, e in meta["files"].items()}
    return [n for n in sorted(ours.keys() | theirs.keys()) if ours.get(n) != theirs.get(n)]


def publish(
    dataset_id: str,
    to: str | os.PathLike[str],
    cache_dir: str | os.PathLike[str] | None = None,
    cards_dir: str | os.PathLike[str] | None = None,
    progress: bool = False,
) -> Path | str:
    """Write a dataset into the mirror ``to`` (got first, see :func:`get`) as its assets and
    its entries of ``manifest.json``; returns ``to`` (a Path for a folder).

    ``to`` is a folder, or a URI that ``pyarrow.fs.FileSystem.from_uri`` opens (``s3://``,
    ``gs://``, ``file://``, ...). Refuses files whose SHA-256 differs from the committed
    metadata.json: a download would refuse them too. Entries of the dataset's earlier assets
    (another part count, or the old single-file layout) leave the manifest, and their files go.
    """
    spec = parse_id(dataset_id)
    got = get(spec.id, None, cache_dir, cards_dir, progress=progress)
    ref = reference_metadata(spec.id, cards_dir)
    meta = json.loads((got.path / "metadata.json").read_text(encoding="utf-8"))
    if set(meta["files"]) != set(ref["files"]):
        raise DatasetError(
            f"{got.path}: {len(meta['files'])} part files, the committed metadata.json lists "
            f"{len(ref['files'])}; rebuild it with --episodes {ref['total_episodes']}"
        )
    entries = {}
    for name, entry in ref["files"].items():
        src = got.path / name
        sha = file_sha256(src)
        if sha != entry["sha256"]:
            raise DatasetError(
                f"{src}: SHA-256 {sha} differs from the committed metadata.json "
                f"({entry['sha256']}); downloads would refuse it, so it is not "
                "published (was it built with other versions of pyarrow or zstd?)"
            )
        entries[spec.asset_name(name)] = {
            "dataset_id": spec.id,
            "file": name,
            "bytes": src.stat().st_size,
            "sha256": sha,
        }
    target = _MirrorTarget(to)
    manifest: dict[str, Any] = {"format": "recallgrid-datasets-mirror", "version": 1, "assets": {}}
    old_text = target.read_text(MANIFEST)
    if old_text is not None:
        try:
            manifest["assets"].update(json.loads(old_text).get("assets", {}))
        except ValueError as e:
            raise DatasetError(f"{target.where(MANIFEST)}: not valid JSON: {e}") from e
    stale = [
        a
        for a, e in manifest["assets"].items()
        if isinstance(e, dict) and e.get("dataset_id") == spec.id and a not in entries
    ]
    for asset, entry in entries.items():
        target.copy_in(got.path / entry["file"], asset)
    for asset in stale:
        del manifest["assets"][asset]
    manifest["assets"].update(entries)
    manifest["assets"] = dict(sorted(manifest["assets"].items()))
    target.write_text(MANIFEST, json.dumps(manifest, indent=2) + "\n")
    for asset in stale:
        target.delete(asset)
    return target.result


class _MirrorTarget:
    """A mirror's flat folder: local (files written atomically) or behind a URI that pyarrow's
    filesystems open (written in place; the manifest last)."""

    def __init__(self, to: str | os.PathLike[str]) -> None:
        text = os.fspath(to)
        self.uri = text if "://" in text else None
        self.result: Path | str = Path(text) if self.uri is None else text
        if self.uri is None:
            self.root = Path(text)
            self.root.mkdir(parents=True, exist_ok=True)
            return
        import pyarrow as pa
        import pyarrow.fs as pafs

        try:
            self.fs, self.path = pafs.FileSystem.from_uri(self.uri)
            self.fs.create_dir(self.path, recursive=True)
        except (pa.ArrowException, OSError, ValueError) as e:
            raise DatasetError(f"--to {self.uri}: cannot open it as a mirror: {e}") from e

    def where(self, name: str) -> str:
        return str(self.root / name) if self.uri is None else f"{self.uri.rstrip('/')}/{name}"

    def read_text(self, name: str) -> str | None:
        if self.uri is None:
            path = self.root / name
            return path.read_text(encoding="utf-8") if path.is_file() else None
        import pyarrow.fs as pafs

        full = f"{self.path.rstrip('/')}/{name}"
        if self.fs.get_file_info(full).type != pafs.FileType.File:
            return None
        with self.fs.open_input_stream(full) as f:
            return bytes(f.read()).decode("utf-8")

    def copy_in(self, src: Path, name: str) -> None:
        if self.uri is None:

            def copy(tmp: Path) -> None:
                shutil.copyfile(src, tmp)

            atomic_write(self.root / name, copy)
            return
        with (
            open(src, "rb") as f,
            self.fs.open_output_stream(f"{self.path.rstrip('/')}/{name}") as out,
        ):
            shutil.copyfileobj(f, out, 1 << 20)

    def write_text(self, name: str, text: str) -> None:
        if self.uri is None:
            write_text(text, self.root / name)
            return
        with self.fs.open_output_stream(f"{self.path.rstrip('/')}/{name}") as out:
            out.write(text.encode("utf-8"))

    def delete(self, name: str) -> None:
        if self.uri is None:
            (self.root / name).unlink(missing_ok=True)
            return
        import pyarrow.fs as pafs

        full = f"{self.path.rstrip('/')}/{name}"
        if self.fs.get_file_info(full).type == pafs.FileType.File:
            self.fs.delete_file(full)


def _bar_bytes(bar: _ByteProgress, task: int, base: int, done: int, total: int | None) -> None:
    bar.update(task, base + done)


class _ByteProgress:
    """A rich progress bar of bytes, or nothing."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self._p: Any = None

    def __enter__(self) -> _ByteProgress:
        if self.enabled:
            from rich.progress import DownloadColumn, Progress, TransferSpeedColumn

            self._p = Progress(
                *Progress.get_default_columns(), DownloadColumn(), TransferSpeedColumn()
            )
            self._p.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        if self._p is not None:
            self._p.__exit__(*exc)

    def add(self, desc: str, total: int) -> int:
        return self._p.add_task(desc, total=total) if self._p is not None else 0

    def update(self, task: int, completed: int) -> None:
        if self._p is not None:
            self._p.update(task, completed=completed)
