# The slope-mapping stack for a robot whose ROS 2 runs on rmw_zenoh: no zenoh-bridge-ros2dds.
#   rmw_zenohd  rmw_zenoh's Zenoh router (ROS 2 Jazzy's rmw_zenoh_cpp), tcp/[::]:7447
#   slopemap    the service, a client of that router, ros2.enabled: a node of the ROS 2 graph itself
#
#   docker compose -f deploy/docker-compose.ros2.yml up -d --build
#
# Host networking, as for the ROS 2 nodes of the robot: they reach the router on localhost:7447
# (rmw_zenoh's default). If the robot already runs `ros2 run rmw_zenoh_cpp rmw_zenohd`, start the
# slopemap service alone: `docker compose -f deploy/docker-compose.ros2.yml up -d slopemap`.
# NS is the namespace of the topics (/robot/slope_map/costmap); ROS_DOMAIN_ID the robot's domain.
name: slopemap-ros2

services:
  rmw_zenohd:
    build:
      context: .
      dockerfile: rmw_zenohd.Dockerfile
    image: slopemap-rmw-zenohd:jazzy
    network_mode: host
    restart: unless-stopped
    environment:
      ROS_DOMAIN_ID: "${ROS_DOMAIN_ID:-0}"

  slopemap:
    build:
      context: ..
      dockerfile: Dockerfile
    image: slopemap:0.1.0
    network_mode: host
    restart: unless-stopped
    init: true
    read_only: true
    tmpfs:
      - /tmp
    depends_on:
      - rmw_zenohd
    environment:
      SLOPEMAP_KEYS__NS: "${NS:-robot}"
      SLOPEMAP_ROS2__ENABLED: "true"
      ROS_DOMAIN_ID: "${ROS_DOMAIN_ID:-0}"
      SLOPEMAP_LOG__LEVEL: "${SLOPEMAP_LOG_LEVEL:-INFO}"
    volumes:
      - ./slopemap.toml:/etc/slopemap/slopemap.toml:ro
      - ./zenoh/client.json5:/etc/slopemap/zenoh.json5:ro
