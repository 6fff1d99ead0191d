"""ament_python build of knee_fsm_ic for colcon (the pip install uses the root pyproject.toml)."""

from glob import glob

from setuptools import find_packages, setup

setup(
    name="knee_fsm_ic",
    version="0.1.0",
    packages=find_packages(),
    package_data={"knee_fsm_ic": ["config/*.yaml", "config/*/*.yaml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/knee_fsm_ic"]),
        ("share/knee_fsm_ic", ["package.xml"]),
        ("share/knee_fsm_ic/config", glob("knee_fsm_ic/config/*.yaml")),
    ],
    zip_safe=True,
    entry_points={"console_scripts": [
        "kneesim-fsm-ic = knee_fsm_ic.fsm_node:main",
    ]},
)
