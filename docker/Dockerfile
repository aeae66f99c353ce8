# pneu-rig on ROS 2 Jazzy (Ubuntu 24.04). Build from the repository root:
#   docker build -f docker/Dockerfile -t pneu-rig .
# ROS 2 comes from apt here (never the ros-jazzy-* PyPI wheels on top of apt ROS); Python
# libraries come from apt where Ubuntu has them, the rest from pip at the versions of
# docker/requirements.txt, which tests/test_foundation.py checks against requirements.lock.
FROM ros:jazzy-ros-base

RUN apt-get update && apt-get install -y --no-install-recommends \
        python3-pip \
        python3-numpy \
        python3-yaml \
        ros-jazzy-rclpy \
        ros-jazzy-std-msgs \
        ros-jazzy-sensor-msgs \
        ros-jazzy-std-srvs \
        ros-jazzy-rosgraph-msgs \
        ros-jazzy-rmw-fastrtps-cpp \
    && rm -rf /var/lib/apt/lists/*

COPY docker/requirements.txt /tmp/requirements.txt
RUN pip install --break-system-packages --no-cache-dir -r /tmp/requirements.txt

WORKDIR /ws
COPY src/ /ws/src/
RUN . /opt/ros/jazzy/setup.sh && colcon build --event-handlers console_direct-

COPY docker/entrypoint.sh /entrypoint.sh
RUN chmod +x /entrypoint.sh
ENTRYPOINT ["/entrypoint.sh"]
CMD ["ros2", "run", "pneu_experiment", "batch", "--out", "/results/batch"]
