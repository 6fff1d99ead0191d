# kneesim in a ROS 2 Jazzy image: the packages of src/ built with colcon in ros_ws/,
# the same console scripts and YAML parameters as the native install, plus ros2cli,
# ros2 launch and rosbag2 (MCAP) from the image.
#
#   docker build -t kneesim .                                  # add --build-arg DRL=1 for kneesim drl
#   docker run --rm -it -v "$PWD/bags:/kneesim/bags" kneesim     # the graph, recording a bag
#   docker run --rm -it --net=host --ipc=host kneesim ros2 topic list   # see README for more
FROM ros:jazzy

# DRL=1: also the deep-RL extras (gymnasium, stable-baselines3, torch) for `kneesim drl`.
# torch comes from the CPU wheel index: PyPI's default torch wheel pulls several GB of CUDA.
ARG DRL=0

# A compiler for pybullet: 3.2.7 has no cp312 wheel, so pip builds it from source (minutes).
RUN apt-get update && apt-get install -y --no-install-recommends \
        python3-pip python3-dev build-essential ros-jazzy-rosbag2-storage-mcap \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /kneesim
COPY . .

# The image's rclpy and message packages are the ROS (the project's ros-wheels extra is for
# hosts without it); every other pinned dependency comes from PyPI, read from pyproject.toml
# so the pins live in one place. --ignore-installed: pip cannot uninstall the apt copies of
# numpy, PyYAML, typing-extensions ... ("no RECORD file"), so it installs over them.
RUN python3 -c "import tomllib; p = tomllib.load(open('pyproject.toml', 'rb'))['project']; \
deps = p['dependencies'] + (p['optional-dependencies']['drl'] if '${DRL}' == '1' else []); \
print('\n'.join(deps))" > /tmp/requirements.txt \
    && pip3 install --break-system-packages --ignore-installed --no-cache-dir \
        --extra-index-url https://download.pytorch.org/whl/cpu -r /tmp/requirements.txt

RUN . /opt/ros/jazzy/setup.sh && cd ros_ws && colcon build --base-paths ../src src

ENV ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
ENTRYPOINT ["/kneesim/ros_ws/entrypoint.sh"]
CMD ["ros2", "launch", "kneesim_bringup", "graph.launch.py", "bag_dir:=/kneesim/bags"]
