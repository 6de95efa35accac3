# rmw_zenoh's router for the ROS 2 profile (docker-compose.ros2.yml): ROS 2 Jazzy with rmw_zenoh_cpp.
ARG ROS_DISTRO=jazzy
FROM ros:${ROS_DISTRO}-ros-base
ARG ROS_DISTRO
RUN apt-get update \
    && apt-get install -y --no-install-recommends ros-${ROS_DISTRO}-rmw-zenoh-cpp \
    && rm -rf /var/lib/apt/lists/*
ENV RMW_IMPLEMENTATION=rmw_zenoh_cpp
CMD ["bash", "-c", "source /opt/ros/${ROS_DISTRO}/setup.bash && exec ros2 run rmw_zenoh_cpp rmw_zenohd"]
