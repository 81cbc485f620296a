"""Progress bars for long work: tqdm, refreshed at most every 30 s when stderr is not a terminal
(cluster and `make all` logs), so a log holds a readable line per half-minute instead of one
carriage-return frame per update."""
from __future__ import annotations

import sys

LOG_INTERVAL_S = 30.0


def progress_bar(iterable=None, **kwargs):
    from tqdm.auto import tqdm

    if not sys.stderr.isatty():
        kwargs.setdefault("mininterval", LOG_INTERVAL_S)
        kwargs.setdefault("maxinterval", LOG_INTERVAL_S)
    return tqdm(iterable, **kwargs)
