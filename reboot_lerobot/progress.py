"""Progress bars for people at a terminal, nothing for programs reading a pipe or a log.

A bar drawn into a pipe glues its last frame to the next printed line (JSON evaluation lines included) and
repeats itself in every log; piped or logged, the commands print their own result lines instead."""

from __future__ import annotations

import sys
from typing import Any

from tqdm import tqdm


def on_terminal(stream: Any = None) -> bool:
    stream = sys.stderr if stream is None else stream
    return bool(getattr(stream, "isatty", lambda: False)())


def progress_bar(iterable: Any = None, disable: bool = False, **kwargs: Any) -> tqdm:
    """`tqdm(...)` drawn only when its stream (stderr by default) is a terminal."""
    return tqdm(iterable, disable=disable or not on_terminal(kwargs.get("file")), **kwargs)


def quiet_library_bars() -> None:
    """Silence the `datasets` / Hugging Face Hub bars (e.g. the "Map" bar of every episode save) unless on a
    terminal."""
    if on_terminal():
        return
    import datasets
    from huggingface_hub.utils import disable_progress_bars

    datasets.disable_progress_bars()
    disable_progress_bars()
