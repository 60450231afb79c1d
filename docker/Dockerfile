# syntax=docker/dockerfile:1
# icl-ros on ROS 2 Jazzy. Build from the repository root (the build context):
#   docker build -f docker/Dockerfile -t icl-ros .
#   docker run --rm icl-ros                                   # the demo (icl demo)
#   docker run --rm -it icl-ros ros2 launch icl_bringup icl.launch.py
# Never built in the development sandbox (it has no Docker engine); docker/README.md says what was
# checked instead.
ARG ROS_IMAGE=ros:jazzy-ros-base-noble

# --- stage 1: pybullet as a wheel --------------------------------------------------------------
# ros:jazzy is Python 3.12, and PyPI has no cp312 wheel of pybullet 3.2.7, only its sdist, which
# compiles Bullet (time not measured here). Built once here; the runtime stage only installs it.
FROM ${ROS_IMAGE} AS pybullet-wheel
ARG SETUPTOOLS_VERSION=79.0.1
RUN apt-get update \
    && apt-get install -y --no-install-recommends build-essential python3-dev python3-venv \
    && rm -rf /var/lib/apt/lists/*
COPY docker/requirements-runtime.txt /tmp/requirements-runtime.txt
RUN python3 -m venv /opt/wheel-venv \
    && /opt/wheel-venv/bin/pip install --no-cache-dir "setuptools==${SETUPTOOLS_VERSION}" wheel \
    && /opt/wheel-venv/bin/pip wheel --no-cache-dir --no-deps --no-build-isolation --wheel-dir /wheels \
        "$(grep -E '^pybullet==' /tmp/requirements-runtime.txt)"

# --- stage 2: the runtime image ----------------------------------------------------------------
FROM ${ROS_IMAGE} AS runtime
ARG SETUPTOOLS_VERSION=79.0.1
# numpy stays Debian's: the apt ROS message packages are compiled against it (docker/README.md)
ARG NUMPY_VERSION=1.26.4
ENV DEBIAN_FRONTEND=noninteractive \
    PIP_NO_CACHE_DIR=1 \
    RMW_IMPLEMENTATION=rmw_fastrtps_cpp \
    VIRTUAL_ENV=/opt/icl-venv \
    PATH=/opt/icl-venv/bin:${PATH}
RUN apt-get update \
    && apt-get install -y --no-install-recommends python3-venv python3-pip \
    && rm -rf /var/lib/apt/lists/*

# A venv over the system site-packages: the ROS Debian packages (rclpy, messages, launch, colcon,
# numpy, PyYAML) stay visible, pip never touches /usr, and setuptools is pinned in the venv (torch
# requires setuptools on Python 3.12; unpinned, pip would install the newest over Debian's).
COPY --from=pybullet-wheel /wheels /tmp/wheels
COPY docker/requirements-runtime.txt /tmp/requirements-runtime.txt
RUN python3 -m venv --system-site-packages ${VIRTUAL_ENV} \
    && pip install --find-links /tmp/wheels --extra-index-url https://download.pytorch.org/whl/cpu \
        "setuptools==${SETUPTOOLS_VERSION}" "numpy==${NUMPY_VERSION}" -r /tmp/requirements-runtime.txt \
    && rm -rf /tmp/wheels

# The packages only: no tests/, bench/ or development tools in the image.
WORKDIR /icl
COPY src /icl/src
COPY ros_ws/src /icl/ros_ws/src
# colcon from the venv's python, so that the installed executables run with the venv's packages
RUN . /opt/ros/jazzy/setup.sh \
    && cd /icl/ros_ws \
    && python -m colcon build --base-paths src \
    && rm -rf build log

COPY docker/entrypoint.sh /icl/docker/entrypoint.sh
ENTRYPOINT ["/icl/docker/entrypoint.sh"]
CMD ["ros2", "run", "icl_bringup", "icl", "demo"]
