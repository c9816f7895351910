"""PNGs of the scene: the overview camera and the wrist camera on each target.

uv run scenarios/show_scene.py [--out out/show_scene]
"""

from scenarios.experiments.scene_pictures import main

if __name__ == "__main__":
    raise SystemExit(main())
