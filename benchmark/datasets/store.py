"""Storing datasets: observation spaces as Arrow types and JSON, content checksums, atomic
Parquet and text writes, part files and staging folders moved into place whole, and reading
Parquet back with a clear error."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from gymnasium import spaces

from benchmark.datasets.spec import CACHE_ENV, PARQUET_COMPRESSION, DatasetError


def _arrow_type(space: spaces.Space) -> pa.DataType:
    t = pa.from_numpy_dtype(space.dtype)
    for n in reversed(space.shape or ()):
        t = pa.list_(t, n)
    return t


def observation_type(obs_space: spaces.Dict, keys: Sequence[str] | None = None) -> pa.StructType:
    """The Arrow type of one observation (or of its ``keys``): a struct of nested fixed-size
    lists."""
    keys = list(obs_space.spaces) if keys is None else keys
    return pa.struct([(k, _arrow_type(obs_space[k])) for k in keys])


def _to_arrow(values: np.ndarray, space: spaces.Space) -> pa.Array:
    arr: pa.Array = pa.array(np.ascontiguousarray(values, space.dtype).reshape(-1))
    for n in reversed(space.shape or ()):
        arr = pa.FixedSizeListArray.from_arrays(arr, n)
    return arr


def observations_to_arrow(
    obs: dict[str, np.ndarray], obs_space: spaces.Dict, keys: Sequence[str] | None = None
) -> pa.StructArray:
    """(S, ...) observation arrays (all keys of the space, or ``keys``) as one struct array of
    S rows."""
    keys = list(obs_space.spaces) if keys is None else list(keys)
    return pa.StructArray.from_arrays([_to_arrow(obs[k], obs_space[k]) for k in keys], names=keys)


def _leaf_values(arr: pa.Array | pa.ChunkedArray) -> pa.Array:
    if isinstance(arr, pa.ChunkedArray):
        arr = arr.combine_chunks()
    while pa.types.is_fixed_size_list(arr.type):
        arr = arr.flatten()
    return arr


def observations_from_arrow(
    column: pa.Array | pa.ChunkedArray, obs_space: spaces.Dict
) -> dict[str, np.ndarray]:
    """A struct column back as (S, ...) arrays with the space's dtypes, one per field of the
    struct (all keys of the space, or some of them)."""
    if isinstance(column, pa.ChunkedArray):
        column = column.combine_chunks()
    n = len(column)
    out = {}
    for f in column.type:
        s = obs_space[f.name]
        leaf = _leaf_values(column.field(f.name))
        out[f.name] = (
            leaf.to_numpy(zero_copy_only=False)
            .astype(s.dtype, copy=False)
            .reshape(n, *(s.shape or ()))
        )
    return out


def type_name(t: pa.DataType) -> str:
    """A type's description that we control (pyarrow's own ``str`` has changed over versions)."""
    if pa.types.is_fixed_size_list(t):
        return f"fixed_size_list[{t.list_size}]<{type_name(t.value_type)}>"
    if pa.types.is_struct(t):
        return "struct<" + ",".join(f"{f.name}:{type_name(f.type)}" for f in t) + ">"
    if pa.types.is_boolean(t):
        return "bool"
    if pa.types.is_integer(t) or pa.types.is_floating(t):
        return np.dtype(t.to_pandas_dtype()).name
    raise TypeError(f"no canonical form for Arrow type {t}")


def _hash_column(h: Any, name: str, arr: pa.Array) -> None:
    if arr.null_count:
        raise DatasetError(f"column {name!r} has nulls; datasets have none")
    h.update(f"{name}:{type_name(arr.type)}:{len(arr)}\n".encode())
    if pa.types.is_struct(arr.type):
        for i, f in enumerate(arr.type):
            _hash_column(h, f"{name}.{f.name}", arr.field(i))
        return
    values = _leaf_values(arr).to_numpy(zero_copy_only=False)
    if values.dtype == np.bool_:
        values = values.view(np.uint8)  # the same bytes as astype(uint8), without a copy
    h.update(np.ascontiguousarray(values.astype(values.dtype.newbyteorder("<"), copy=False)).data)


def content_checksum(table: pa.Table) -> str:
    """SHA-256 over the column names, our own type names and the little-endian column values.

    It depends only on the data, never on how Parquet encoded it.
    """
    h = hashlib.sha256()
    for name in table.column_names:
        col = table.column(name)
        col = col.combine_chunks() if col.num_chunks != 1 else col.chunk(0)
        _hash_column(h, name, col)
    return "sha256:" + h.hexdigest()


def file_sha256(path: Path) -> str:
    """The SHA-256 of a file's bytes, as ``sha256:<hex>``."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return "sha256:" + h.hexdigest()


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def file_mode() -> int:
    """The mode of a new file (0644 under the usual umask 022): what ``open`` would give, where
    ``mkstemp`` gives 0600."""
    return 0o666 & ~_umask()


def staging_folder(target: Path) -> Path:
    """A new empty folder beside ``target`` (hidden, on the same filesystem), to be moved into
    place by :func:`replace_folder`; with the mode a plain ``mkdir`` would give it."""
    target.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{target.name}.staging-", dir=target.parent))
    os.chmod(staging, 0o777 & ~_umask())
    return staging


def replace_folder(staging: Path, target: Path) -> None:
    """Move the complete folder ``staging`` to ``target``, replacing what was there whole: a
    reader sees the old folder or the new one, never a mix (at worst, for an instant, none)."""
    old = None
    if target.exists():
        old = Path(tempfile.mkdtemp(prefix=f".{target.name}.old-", dir=target.parent))
        os.replace(target, old / target.name)
    try:
        os.replace(staging, target)
    except BaseException:
        if old is not None:
            os.replace(old / target.name, target)
        raise
    finally:
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)


def atomic_write(path: Path, write: Callable[[Path], None]) -> None:
    """Write ``path`` through ``write(tmp)`` on a temporary file beside it, then rename it in;
    the file gets the mode a plain ``open`` would give it, readable by others."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        write(Path(tmp))
        os.chmod(tmp, file_mode())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _dictionary_columns(schema: pa.Schema) -> list[str]:
    """Parquet leaf paths worth a dictionary: the integer ones (values repeat a lot; floats
    rarely do and their dictionaries cost more time than they save space), but for the bytes
    of a table of steps (the 0/1 MultiBinary fields, which zstd squeezes nearly as well without,
    at less cost)."""
    per_step = "step" in schema.names
    out = []

    def walk(path: str, t: pa.DataType) -> None:
        if pa.types.is_struct(t):
            for f in t:
                walk(f"{path}.{f.name}", f.type)
        elif pa.types.is_fixed_size_list(t):
            walk(f"{path}.list.element", t.value_type)
        elif pa.types.is_integer(t) and not (per_step and t.bit_width == 8):
            out.append(path)

    for f in schema:
        walk(f.name, f.type)
    return out


def _parquet_writer(path: Path, schema: pa.Schema) -> pq.ParquetWriter:
    return pq.ParquetWriter(
        path,
        schema,
        compression=PARQUET_COMPRESSION,
        use_dictionary=_dictionary_columns(schema),
        write_statistics=False,
    )


def write_parquet(table: pa.Table, path: Path) -> None:
    def write(tmp: Path) -> None:
        with _parquet_writer(tmp, table.schema) as w:
            w.write_table(table)

    atomic_write(path, write)


def write_text(text: str, path: Path) -> None:
    def write(tmp: Path) -> None:
        tmp.write_text(text, encoding="utf-8")

    atomic_write(path, write)


def write_part(table: pa.Table, folder: Path, name: str, first: int, count: int) -> dict:
    """Write one part atomically into ``folder``; its entry of ``metadata.json``'s ``files``."""
    path = folder / name
    write_parquet(table, path)
    return {
        "rows": table.num_rows,
        "first_episode": first,
        "episodes": count,
        "bytes": path.stat().st_size,
        "sha256": file_sha256(path),
        "content_sha256": content_checksum(table),
    }


def check_written(staging: Path, files: dict[str, dict[str, Any]]) -> None:
    """Every part the workers reported is in the staging folder, of the size they reported (a
    Ray worker on another node writes to its own disk unless the cache is shared); anything
    else there (the temporary file of a worker killed mid-write, then retried) is removed."""
    for folder in {(staging / name).parent for name in files}:
        for path in folder.iterdir():
            if path.relative_to(staging).as_posix() not in files:
                path.unlink()
    for name, entry in files.items():
        path = staging / name
        size = path.stat().st_size if path.is_file() else None
        if size != entry["bytes"]:
            raise DatasetError(
                f"{path}: written by a worker but {'missing' if size is None else f'{size} bytes'}"
                f" here (expected {entry['bytes']}); on a cluster, put the cache "
                f"(--cache or ${CACHE_ENV}) on a filesystem every node shares"
            )


def serialise_space(space: spaces.Space) -> dict[str, Any]:
    """A JSON-ready description of a space (the Dict, Box, MultiBinary and Discrete we use)."""
    if isinstance(space, spaces.Dict):
        return {"type": "Dict", "spaces": {k: serialise_space(s) for k, s in space.spaces.items()}}
    if isinstance(space, spaces.Discrete):
        return {"type": "Discrete", "n": int(space.n), "dtype": str(space.dtype)}
    if isinstance(space, spaces.MultiBinary):
        return {"type": "MultiBinary", "shape": list(space.shape), "dtype": str(space.dtype)}
    if isinstance(space, spaces.Box):

        def bound(a: np.ndarray) -> Any:
            # JSON has no infinity: write it as the string "inf" / "-inf".
            return np.where(np.isinf(a), np.where(a > 0, "inf", "-inf"), a.astype(object)).tolist()

        return {
            "type": "Box",
            "shape": list(space.shape),
            "dtype": str(space.dtype),
            "low": bound(space.low),
            "high": bound(space.high),
        }
    raise TypeError(f"cannot serialise {space!r}")


def read_parquet(path: Path) -> pa.Table:
    """A Parquet file as a table, or ``DatasetError`` naming the file if it is missing or bad."""
    if not path.is_file():
        raise DatasetError(f"{path}: file missing")
    try:
        return pq.read_table(path)
    except (pa.ArrowException, OSError) as e:
        raise DatasetError(
            f"{path}: not a readable Parquet file (corrupt or truncated?): {e}. "
            "Rebuild or download the dataset again."
        ) from e


def read_metadata(folder: Path) -> dict[str, Any]:
    path = folder / "metadata.json"
    if not path.is_file():
        raise DatasetError(
            f"{folder}: no dataset here (metadata.json missing); "
            "run `recallgrid datasets build ID` or `recallgrid datasets download ID`"
        )
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise DatasetError(f"{path}: not valid JSON: {e}") from e
