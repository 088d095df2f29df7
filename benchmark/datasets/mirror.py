"""Getting datasets: from the cache, a mirror over HTTP (resumed with Range requests) or a local
build, always checked against the committed checksums; and publishing a mirror.

A mirror is a flat folder served by any static HTTP server: each file of a dataset as
``recallgrid-<layout>-<expert>-v0-<file>`` (:meth:`DatasetSpec.asset_name`) and a
``manifest.json`` listing every asset with its dataset, file, bytes and SHA-256.
"""

from __future__ import annotations

import functools
import json
import os
import shutil
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from benchmark.datasets.cards import render_card
from benchmark.datasets.spec import (
    CARDS_DIR,
    DEFAULT_EPISODES,
    FILES,
    MANIFEST,
    URL_ENV,
    DatasetError,
    dataset_dir,
    parse_id,
)
from benchmark.datasets.store import atomic_write, file_mode, file_sha256, write_text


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


def resolve_base_url(explicit: str | None = None) -> str | None:
    """The mirror's URL: ``explicit``, else ``$RECALLGRID_DATASETS_URL``, else None (there is no
    default mirror)."""
    url = explicit or os.environ.get(URL_ENV)
    return url.rstrip("/") if url else None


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
    return json.loads(path.read_text(encoding="utf-8"))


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

    Files are staged in a temporary folder beside the dataset and moved in only once all of
    them match, metadata.json last; a failed or corrupt download leaves nothing behind.
    """
    import pooch
    import requests

    spec = parse_id(dataset_id)
    meta = reference_metadata(spec.id, cards_dir)
    url = resolve_base_url(base_url)
    if url is None:
        raise DatasetError(NO_MIRROR)
    folder = dataset_dir(spec.id, cache_dir)
    folder.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", dir=folder.parent))
    try:
        with _ByteProgress(progress) as bar:
            for name in FILES:
                expected = meta["files"][name]["sha256"]
                task = bar.add(f"{spec.id} {name}", meta["files"][name]["bytes"])
                dl = downloader or ResumingDownloader(
                    retries=retries,
                    backoff=backoff,
                    on_bytes=functools.partial(_bar_bytes, bar, task),
                )
                asset = f"{url}/{spec.asset_name(name)}"
                try:
                    pooch.retrieve(
                        asset, known_hash=expected, fname=name, path=staging, downloader=dl
                    )
                except ValueError as e:
                    raise DatasetError(
                        f"{name} of {spec.id} from {asset}: SHA-256 does not match metadata.json "
                        f"({expected}); the file was refused and removed. ({e})"
                    ) from e
                except requests.RequestException as e:
                    raise DatasetError(f"{name} of {spec.id}: download failed: {e}") from e
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "metadata.json").unlink(missing_ok=True)
        for name in FILES:
            os.chmod(staging / name, file_mode())  # pooch's temporary files are 0600
            os.replace(staging / name, folder / name)
        write_text(json.dumps(meta, indent=2) + "\n", folder / "metadata.json")
        write_text(render_card(meta), folder / "README.md")
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return folder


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


def _cached(folder: Path) -> bool:
    """A complete dataset in ``folder``: metadata.json and files of the sizes it lists."""
    try:
        meta = json.loads((folder / "metadata.json").read_text(encoding="utf-8"))
        return all(
            (folder / n).is_file() and (folder / n).stat().st_size == meta["files"][n]["bytes"]
            for n in FILES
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
    if _cached(folder):
        return Got(spec.id, folder, "cache", "")
    url = resolve_base_url(base_url)
    if url is not None:
        download(spec.id, url, cache_dir, cards_dir, progress=progress)
        return Got(spec.id, folder, "mirror", url)
    ref = reference_metadata(spec.id, cards_dir)
    build(spec.id, ref.get("total_episodes", DEFAULT_EPISODES), cache_dir, progress=progress)
    meta = json.loads((folder / "metadata.json").read_text(encoding="utf-8"))
    differ = [
        n for n in FILES if meta["files"][n]["content_sha256"] != ref["files"][n]["content_sha256"]
    ]
    if differ:
        raise DatasetError(
            f"{spec.id}: the local build in {folder} differs from the committed metadata.json in "
            f"{', '.join(differ)} (content checksum); report it, with `recallgrid --version`"
        )
    return Got(spec.id, folder, "build", "content checksums equal those of metadata.json")


def publish(
    dataset_id: str,
    to: str | os.PathLike[str],
    cache_dir: str | os.PathLike[str] | None = None,
    cards_dir: str | os.PathLike[str] | None = None,
    progress: bool = False,
) -> Path:
    """Write a dataset into the mirror folder ``to`` (got first, see :func:`get`) as its assets
    and an entry of ``manifest.json``; returns the folder.

    Refuses files whose SHA-256 differs from the committed metadata.json: a download would
    refuse them too.
    """
    spec = parse_id(dataset_id)
    got = get(spec.id, None, cache_dir, cards_dir, progress=progress)
    ref = reference_metadata(spec.id, cards_dir)
    out = Path(to)
    out.mkdir(parents=True, exist_ok=True)
    entries = {}
    for name in FILES:
        src = got.path / name
        sha = file_sha256(src)
        if sha != ref["files"][name]["sha256"]:
            raise DatasetError(
                f"{src}: SHA-256 {sha} differs from the committed metadata.json "
                f"({ref['files'][name]['sha256']}); downloads would refuse it, so it is not "
                "published (was it built with other versions of pyarrow or zstd?)"
            )
        asset = spec.asset_name(name)
        dst = out / asset

        def copy(tmp: Path, src: Path = src) -> None:
            shutil.copyfile(src, tmp)

        atomic_write(dst, copy)
        entries[asset] = {
            "dataset_id": spec.id,
            "file": name,
            "bytes": src.stat().st_size,
            "sha256": sha,
        }
    manifest_path = out / MANIFEST
    manifest: dict[str, Any] = {"format": "recallgrid-datasets-mirror", "version": 1, "assets": {}}
    if manifest_path.is_file():
        try:
            old = json.loads(manifest_path.read_text(encoding="utf-8"))
            manifest["assets"].update(old.get("assets", {}))
        except ValueError as e:
            raise DatasetError(f"{manifest_path}: not valid JSON: {e}") from e
    manifest["assets"].update(entries)
    manifest["assets"] = dict(sorted(manifest["assets"].items()))
    write_text(json.dumps(manifest, indent=2) + "\n", manifest_path)
    return out


def _bar_bytes(bar: _ByteProgress, task: int, done: int, total: int | None) -> None:
    bar.update(task, done)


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
