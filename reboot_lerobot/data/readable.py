"""Read the small files everything else trusts, or say which one is damaged and what to do.

A damaged `meta/reboot.json`, `meta/tasks.parquet`, `policy/config.json` or a cut-short `model.safetensors`
otherwise surfaces as a bare `JSONDecodeError`, `UnicodeDecodeError`, `ArrowInvalid` or `SafetensorError` from
deep inside LeRobot, naming no file. These checks are cheap (JSON parses, parquet footers, the safetensors
header against the file's size; no tensor is read) and run where a dataset or checkpoint is opened.
"""

from __future__ import annotations

import json
import struct
from pathlib import Path
from typing import Any

from reboot_lerobot.errors import DamagedFileError

SAFETENSORS = "model.safetensors"
CONFIG = "config.json"
REBOOT_META_FIX = (
    "restore it from a copy of the dataset, or delete it (stock LeRobot does not need it; the kind, "
    "task and reward provenance it records are then lost and the next writer starts it afresh)"
)


def read_json(path: str | Path, fix: str) -> Any:
    """The parsed JSON file, or `DamagedFileError` naming it (cut short, overwritten, not UTF-8)."""
    path = Path(path)
    try:
        return json.loads(path.read_bytes().decode("utf-8"))
    except UnicodeDecodeError as e:
        raise DamagedFileError(path, f"not UTF-8 text at byte {e.start}", fix) from e
    except json.JSONDecodeError as e:
        raise DamagedFileError(path, f"invalid JSON at line {e.lineno} column {e.colno}: {e.msg}", fix) from e


def check_parquet(path: str | Path, fix: str, read: bool = False) -> None:
    """The parquet footer (and with `read`, every row) is readable, or `DamagedFileError` naming the file."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        if read:
            pq.read_table(path).to_pandas()  # decodes every string, as LeRobot's readers do
        else:
            pq.read_metadata(path)
    except (OSError, ValueError, pa.ArrowException) as e:  # UnicodeDecodeError is a ValueError
        raise DamagedFileError(path, f"unreadable parquet: {str(e).splitlines()[0][:200]}", fix) from e


def check_safetensors(path: str | Path, fix: str) -> None:
    """The header parses and the file is as long as the header says (what a cut or overwrite breaks)."""
    path = Path(path)
    size = path.stat().st_size
    try:
        with open(path, "rb") as f:
            head = f.read(8)
            if len(head) < 8:
                raise ValueError(f"{size} bytes, shorter than the 8-byte header length")
            (n,) = struct.unpack("<Q", head)
            if n > size - 8:
                raise ValueError(f"header of {n} bytes in a file of {size}")
            header = json.loads(f.read(n).decode("utf-8"))
        end = max((int(v["data_offsets"][1]) for k, v in header.items() if k != "__metadata__"), default=0)
    except (ValueError, KeyError, TypeError, IndexError, UnicodeDecodeError) as e:
        raise DamagedFileError(path, f"not a complete safetensors file ({e})", fix) from e
    if 8 + n + end != size:
        raise DamagedFileError(
            path, f"cut short or padded: the header describes {8 + n + end} bytes, the file holds {size}", fix
        )


def check_pretrained(folder: str | Path, fix: str) -> None:
    """A LeRobot pretrained folder (`config.json` + `model.safetensors`) that `from_pretrained` can load."""
    folder = Path(folder)
    if not folder.is_dir():
        return  # a Hub id, or missing: the loader's own error names it
    for name in (CONFIG, SAFETENSORS):
        if not (folder / name).is_file():
            raise DamagedFileError(folder / name, "missing", fix)
    read_json(folder / CONFIG, fix)
    check_safetensors(folder / SAFETENSORS, fix)


def check_dataset_meta(root: str | Path) -> None:
    """The metadata files LeRobot and this toolkit read on every open: info.json, stats.json, tasks.parquet
    and meta/reboot.json. (Episode data and metadata files are checked, and repaired or quarantined, by
    repair.py.)"""
    root = Path(root)
    fix = (
        f"restore it from a copy of the dataset (e.g. the Hub's), or re-record into a new root; the episode "
        f"files under {root} are untouched"
    )
    for name in ("info.json", "stats.json"):
        if (root / "meta" / name).is_file():
            read_json(root / "meta" / name, fix)
    if (root / "meta" / "reboot.json").is_file():
        read_json(root / "meta" / "reboot.json", REBOOT_META_FIX)
    if (root / "meta" / "tasks.parquet").is_file():
        check_parquet(root / "meta" / "tasks.parquet", fix, read=True)


def check_task_names(root: str | Path) -> None:
    """Before a repair: a tasks file that opens but whose task names no longer decode (a flipped byte) is
    refused naming it; one that does not open at all (cut short) is left to the repair, which rebuilds it."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = Path(root) / "meta" / "tasks.parquet"
    try:
        pq.read_table(path)
    except (OSError, pa.ArrowException):
        return
    check_parquet(
        path,
        f"delete it: the next open rebuilds it from the episodes' metadata (or restore it from a "
        f"copy of the dataset); nothing else under {root} is touched",
        read=True,
    )


def check_torch_zip(path: str | Path, fix: str) -> None:
    """A `torch.save` file is a zip archive: its central directory and every member's CRC must check out (a
    cut or overwritten file fails here, before `torch.load` reports it as an unpickling or version
    problem)."""
    import zipfile

    try:
        with zipfile.ZipFile(path) as z:
            bad = z.testzip()
    except (zipfile.BadZipFile, OSError, EOFError, ValueError) as e:
        raise DamagedFileError(
            path, f"cut short or overwritten: not a complete torch zip archive ({e})", fix
        ) from e
    if bad is not None:
        raise DamagedFileError(path, f"member {bad} fails its CRC check", fix)


__all__ = ["check_dataset_meta", "check_parquet", "check_pretrained", "check_safetensors", "check_task_names",
           "check_torch_zip", "read_json"]
