"""ament_python build of drl_agents for colcon (the pip install uses the root pyproject.toml)."""

from glob import glob

from setuptools import find_packages, setup

setup(
    name="drl_agents",
    version="0.1.0",
    packages=find_packages(),
    package_data={"drl_agents": ["config/*.yaml", "config/*/*.yaml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/drl_agents"]),
        ("share/drl_agents", ["package.xml"]),
        ("share/drl_agents/config", glob("drl_agents/config/*.yaml")),
    ],
    zip_safe=True,
)
