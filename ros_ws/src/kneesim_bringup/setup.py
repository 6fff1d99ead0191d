"""ament_python package holding the ros2 launch file of the node graph."""

from glob import glob

from setuptools import setup

setup(
    name="kneesim_bringup",
    version="0.1.0",
    packages=[],
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/kneesim_bringup"]),
        ("share/kneesim_bringup", ["package.xml"]),
        ("share/kneesim_bringup/launch", glob("launch/*.launch.py")),
    ],
    zip_safe=True,
)
