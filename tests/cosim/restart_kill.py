"""Run a scene through cosim.run.execute and SIGKILL this process right after macro step N.

    python tests/cosim/restart_kill.py SCENE.toml OUT.h5 N [KEY=VALUE ...]

Used by test_restart.py: the kill comes after step N's frame and checkpoint are on disk, as a
kill -9 from outside would at that moment."""

import os
import signal
import sys

from cosim.run import build, execute
from cosim.scene import load_scene


def main() -> None:
    scene_path, out, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
    scene = load_scene(scene_path, sys.argv[4:])
    run, coupler = build(scene)

    def progress(c, record):
        if len(c.records) == n:
            os.kill(os.getpid(), signal.SIGKILL)

    execute(scene, run, coupler, out, progress=progress)


if __name__ == "__main__":
    main()
