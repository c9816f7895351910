"""Run scenario files (TOML, docs/scenario-files.md), every section of them: the servo, and
certify-then-servo where a file has an ``[estimation]`` section.

    uv run scenarios/run.py FILE.toml [FILE.toml ...] [--out DIR] [--only NAME] [options]

``--help`` lists the options. Each run writes <out>/<name>.json and <out>/<name>.rrd (open with
``uv run rerun <out>/<name>.rrd``); a bad file or option is one line and exit status 2.
"""

from scenarios.core.run_files import main

if __name__ == "__main__":
    raise SystemExit(main())
