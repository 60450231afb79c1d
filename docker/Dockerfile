# icl-ros on a real ROS 2 Jazzy install. Build from the repository root:
#   docker build -f docker/Dockerfile -t icl-ros .
#   docker run --rm icl-ros                      # runs the demo
#   docker run --rm -it icl-ros bash             # a shell with ROS and the workspace sourced
# Not built in the development sandbox (it has no Docker engine); see docker/README.md.
FROM ros:jazzy-ros-base-noble

ENV DEBIAN_FRONTEND=noninteractive \
    PIP_NO_CACHE_DIR=1 \
    PIP_BREAK_SYSTEM_PACKAGES=1 \
    RMW_IMPLEMENTATION=rmw_fastrtps_cpp \
    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST

RUN apt-get update \
    && apt-get install -y --no-install-recommends python3-pip \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /icl
# Python dependencies first (a layer that changes only with requirements.txt). The image already
# has ROS (rclpy, the message packages, Fast DDS, ament_package) and colcon as Debian packages,
# so the PyPI wheels of those (ros-jazzy-*, colcon-*) are left out; torch comes as a CPU wheel.
COPY requirements.txt /icl/requirements.txt
RUN grep -v -E '^(ros-jazzy-|colcon-)' requirements.txt > /tmp/requirements-image.txt \
    && pip3 install --ignore-installed \
        --extra-index-url https://download.pytorch.org/whl/cpu \
        -r /tmp/requirements-image.txt

COPY . /icl
RUN . /opt/ros/jazzy/setup.sh \
    && cd ros_ws \
    && colcon build --base-paths src \
    && rm -rf build log

ENTRYPOINT ["/icl/docker/entrypoint.sh"]
CMD ["ros2", "run", "icl_bringup", "icl", "demo"]
