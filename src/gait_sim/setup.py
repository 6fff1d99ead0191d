"""ament_python build of gait_sim for colcon (the pip install uses the root pyproject.toml)."""

from glob import glob

from setuptools import find_packages, setup

setup(
    name="gait_sim",
    version="0.1.0",
    packages=find_packages(),
    package_data={"gait_sim": ["config/*.yaml", "config/*/*.yaml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/gait_sim"]),
        ("share/gait_sim", ["package.xml"]),
        ("share/gait_sim/config", glob("gait_sim/config/*.yaml")),
    ],
    zip_safe=True,
    entry_points={"console_scripts": [
        "kneesim-plant = gait_sim.plant_node:main",
    ]},
)
