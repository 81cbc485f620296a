"""docs/results.md, rendered from an artifact store and the bench JSON (``make results``).

    python -m pipeline.results [--out docs/results.md] [--bench DIR] [--readme README.md]
                               [--link-prefix ../artifacts] [key=value ...]

Reads each stage's LATEST artifact (``<store>/<stage>/LATEST``, see pipeline.artifacts.store):
rhp-report's success.csv / timing.csv / lg_timing.csv (thesis Tables 2-5, the thesis's numbers
are columns of those tables), augment's table6.md, train-oracle's and gait-map's manifest
metrics, evaluate's and validate-gait's report.md, validate's summary.csv, and every
``<bench>/*.json`` (artifacts/bench/ by default). Nothing is typed in: a table whose source is
missing says so. Every section names the artifact version, commit and date it came from. With
``--readme``, the block between ``<!-- results:begin -->`` and ``<!-- results:end -->`` of that
file is replaced by the headline table. Only the standard library: it runs wherever the store is.
"""

from pipeline.results.render import BEGIN, END, main, render, update_readme

__all__ = ["BEGIN", "END", "main", "render", "update_readme"]
