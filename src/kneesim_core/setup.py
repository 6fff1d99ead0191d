"""ament_python build of kneesim_core for colcon (the pip install uses the root pyproject.toml)."""

from setuptools import find_packages, setup

setup(
    name="kneesim_core",
    version="0.1.0",
    packages=find_packages(),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/kneesim_core"]),
        ("share/kneesim_core", ["package.xml"]),
    ],
    zip_safe=True,
)
