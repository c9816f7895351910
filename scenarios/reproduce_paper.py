"""The paper's own setting (free-flying camera): Figs. 1–4 and the claims table of
docs/reproduction.md (``--readme`` rewrites it).

    uv run scenarios/reproduce_paper.py [--out DIR] [--readme]
"""

from scenarios.paper.reproduce import main

if __name__ == "__main__":
    raise SystemExit(main())
