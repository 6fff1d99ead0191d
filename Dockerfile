# kneesim in a ROS 2 Jazzy image: the same packages and entry points as the
# native install (pyproject.toml), plus ros2cli / rosbag2 from the image.
FROM ros:jazzy
RUN apt-get update && apt-get install -y --no-install-recommends python3-pip python3-venv \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /kneesim
COPY . .
# The image's rclpy is used (the pip ROS wheels are for a bare Python); the other
# pinned dependencies come from PyPI.
RUN python3 -m venv --system-site-packages /opt/venv \
    && /opt/venv/bin/pip install --no-deps -e . \
    && /opt/venv/bin/pip install numpy==2.4.6 scipy==1.17.1 osqp==1.1.3 pybullet==3.2.7 \
       mcap==1.6.0 rosbags==0.11.9 PyYAML==6.0.4 matplotlib==3.11.2 tqdm==4.70.1 pydantic==2.14.4
RUN . /opt/ros/jazzy/setup.sh && cd ros_ws && colcon build --base-paths ../src
ENV PATH=/opt/venv/bin:$PATH
CMD ["kneesim", "walk", "--subject", "AB1", "--task", "treadmill", "--seconds", "60", "--out", "/kneesim/out/walk"]
