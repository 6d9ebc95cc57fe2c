"""Ships ``dexbench-gymnasium.pth`` at the site-packages root (see ``dexbench/_gym_hook.py``)."""

import os

from setuptools import setup
from setuptools.command.build_py import build_py

PTH = "dexbench-gymnasium.pth"


class BuildPyWithPth(build_py):
    def run(self):
        super().run()
        self.copy_file(PTH, os.path.join(self.build_lib, PTH))


setup(cmdclass={"build_py": BuildPyWithPth})
