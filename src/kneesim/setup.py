"""ament_python build of kneesim for colcon (the pip install uses the root pyproject.toml)."""

from glob import glob

from setuptools import find_packages, setup

setup(
    name="kneesim",
    version="0.1.0",
    packages=find_packages(),
    package_data={"kneesim": ["config/*.yaml", "config/*/*.yaml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/kneesim"]),
        ("share/kneesim", ["package.xml"]),
        ("share/kneesim/config", glob("kneesim/config/*.yaml")),
    ],
    zip_safe=True,
    entry_points={"console_scripts": [
        "kneesim = kneesim.cli:main",
        "kneesim-recorder = kneesim.ros_tools.recorder_node:main",
        "kneesim-loop-pair = kneesim.ros_tools.loop_pair:main",
    ]},
)
