"""Fetching datasets from a mirror over HTTP, resumed with Range requests and checked against
the committed checksums."""

from __future__ import annotations

import functools
import json
import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from benchmark.datasets.cards import render_card
from benchmark.datasets.spec import (
    CARDS_DIR,
    DEFAULT_BASE_URL,
    FILES,
    URL_ENV,
    DatasetError,
    dataset_dir,
    parse_id,
)
from benchmark.datasets.store import write_text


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


def resolve_base_url(explicit: str | None = None) -> str:
    """The release URL: ``explicit``, ``$RECALLGRID_DATASETS_URL`` or :data:`DEFAULT_BASE_URL`."""
    return (explicit or os.environ.get(URL_ENV) or DEFAULT_BASE_URL).rstrip("/")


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
            os.replace(staging / name, folder / name)
        write_text(json.dumps(meta, indent=2) + "\n", folder / "metadata.json")
        write_text(render_card(meta), folder / "README.md")
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return folder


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
