"""A robustness study: thousands of runs (in-process or on Dask), one Parquet data set
(docs/studies.md).

    uv run scenarios/study.py SPEC.toml --out DIR [--workers N | --scheduler ADDRESS] [--resume]
"""

from scenarios.study.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
