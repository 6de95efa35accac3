# The vehicle's slope-mapping stack on the autonomy computer:
#   router      zenohd: the hub, the fleet link, and the latest tile per key (storage)
#   slopemap    the service, a client of the router
#   ros2-bridge zenoh-bridge-ros2dds: ROS 2 inputs in, costmap and grid_map out
#
#   docker compose -f deploy/docker-compose.yml up -d --build
#   docker compose -f deploy/docker-compose.yml -f deploy/docker-compose.secure.yml up -d   (mTLS + ACL)
#
# Host networking throughout: DDS discovery needs the host's interfaces (multicast), and the
# router's 7447 is then reachable by the vehicle's other Zenoh programs and by the fleet.
# One namespace per vehicle: NS here, and the bridge's "namespace" ("/robot" in its config).
name: slopemap

services:
  router:
    image: eclipse/zenoh:1.10.2
    network_mode: host
    restart: unless-stopped
    command: ["-c", "/etc/zenoh/router.json5"]
    environment:
      RUST_LOG: "${RUST_LOG:-info}"
    volumes:
      - ./zenoh/router.json5:/etc/zenoh/router.json5:ro

  slopemap:
    build:
      context: ..
      dockerfile: Dockerfile
    image: slopemap:0.1.0
    network_mode: host
    restart: unless-stopped
    init: true
    # as `make image-test` runs it: nothing on the root file system is written; the shipped kernel
    # cache is copied to /tmp at start
    read_only: true
    tmpfs:
      - /tmp
    depends_on:
      - router
    environment:
      # serve and the image's healthcheck both read this, so both look at the same keys
      SLOPEMAP_KEYS__NS: "${NS:-robot}"
      SLOPEMAP_LOG__LEVEL: "${SLOPEMAP_LOG_LEVEL:-INFO}"
    volumes:
      - ./slopemap.toml:/etc/slopemap/slopemap.toml:ro
      - ./zenoh/client.json5:/etc/slopemap/zenoh.json5:ro

  ros2-bridge:
    image: eclipse/zenoh-bridge-ros2dds:1.10.2
    network_mode: host
    restart: unless-stopped
    depends_on:
      - router
    command: ["-c", "/etc/zenoh/bridge-ros2dds.json5"]
    environment:
      ROS_DOMAIN_ID: "${ROS_DOMAIN_ID:-0}"
      RUST_LOG: "${RUST_LOG:-info}"
    volumes:
      - ./zenoh/bridge-ros2dds.json5:/etc/zenoh/bridge-ros2dds.json5:ro
