"""Screenshots of recordings in the real Rerun viewer (native, headless, 127.0.0.1 only).

uv run scenarios/screenshots.py [--out out/screenshots] [--docs]
"""

from scenarios.viewer.screenshots import main

if __name__ == "__main__":
    raise SystemExit(main())
