# kneesim in a ROS 2 Jazzy image: the packages of src/ built with colcon in ros_ws/,
# the same console scripts and YAML parameters as the native install, plus ros2cli,
# ros2 launch and rosbag2 (MCAP) from the image.
#
#   docker build -t kneesim .
#   docker run --rm -it -v "$PWD/bags:/kneesim/bags" kneesim          # the graph, recording a bag
#   docker run --rm -it --net=host kneesim ros2 topic list             # see README for more
FROM ros:jazzy

RUN apt-get update && apt-get install -y --no-install-recommends \
        python3-pip ros-jazzy-rosbag2-storage-mcap \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /kneesim
COPY . .

# The image's rclpy and message packages replace the ros-jazzy-* wheels of pyproject.toml;
# every other pinned dependency comes from PyPI, read from pyproject.toml so the pins live
# in one place.
RUN python3 -c "import tomllib; deps = tomllib.load(open('pyproject.toml', 'rb'))['project']['dependencies']; \
print('\n'.join(d for d in deps if not d.startswith('ros-jazzy-')))" > /tmp/requirements.txt \
    && pip3 install --break-system-packages --no-cache-dir -r /tmp/requirements.txt

RUN . /opt/ros/jazzy/setup.sh && cd ros_ws && colcon build --base-paths ../src src

ENV ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
ENTRYPOINT ["/kneesim/ros_ws/entrypoint.sh"]
CMD ["ros2", "launch", "kneesim_bringup", "graph.launch.py", "bag_dir:=/kneesim/bags"]
