"""Progress reporting shared by the CLI commands: a (stage text, fraction) callback drawn as a
tqdm bar on a terminal. The bar appears on the first report, so an early error prints only its
one line; when stderr is not a terminal there is no bar at all."""
from __future__ import annotations

import contextlib
from typing import Callable, Iterator

from tqdm import tqdm

Progress = Callable[[str, float], None]  # (stage text, fraction done in [0, 1])


@contextlib.contextmanager
def tqdm_progress(desc: str) -> Iterator[Progress]:
    bar: tqdm | None = None

    def report(stage: str, frac: float) -> None:
        nonlocal bar
        if bar is None:
            # disable=None: no bar when stderr is not a terminal (logs and pipes get only messages)
            bar = tqdm(total=100, desc=desc, bar_format="{desc}: {percentage:3.0f}%|{bar}| {elapsed} {postfix}",
                       disable=None)
        bar.set_postfix_str(stage)
        bar.update(max(0, round(frac * 100) - bar.n))

    try:
        yield report
    finally:
        if bar is not None:
            bar.close()
