"""ament_python build of pice_tuner for colcon (the pip install uses the root pyproject.toml)."""

from glob import glob

from setuptools import find_packages, setup

setup(
    name="pice_tuner",
    version="0.1.0",
    packages=find_packages(),
    package_data={"pice_tuner": ["config/*.yaml", "config/*/*.yaml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/pice_tuner"]),
        ("share/pice_tuner", ["package.xml"]),
        ("share/pice_tuner/config", glob("pice_tuner/config/*.yaml")),
    ],
    zip_safe=True,
    entry_points={"console_scripts": [
        "kneesim-impedance-update = pice_tuner.update_node:main",
        "kneesim-policy-server = pice_tuner.policy_server_node:main",
    ]},
)
