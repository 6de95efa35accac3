# Overlay: the same stack over mutual TLS with the router's access-control policy.
#
#   deploy/certs/make-certs.sh          # once, and again to renew (deploy/README.md)
#   docker compose -f deploy/docker-compose.yml -f deploy/docker-compose.secure.yml up -d
#
# Each container mounts the certificate directory read-only at /etc/slopemap/certs. The
# slopemap container runs as uid 10001: its key (slopemap-key.pem) must be readable by it.
services:
  router:
    volumes:
      - ./zenoh/secure/router.json5:/etc/zenoh/router.json5:ro
      - ./certs:/etc/slopemap/certs:ro

  slopemap:
    volumes:
      - ./zenoh/secure/slopemap.json5:/etc/slopemap/zenoh.json5:ro
      - ./certs:/etc/slopemap/certs:ro

  ros2-bridge:
    volumes:
      - ./zenoh/secure/bridge-ros2dds.json5:/etc/zenoh/bridge-ros2dds.json5:ro
      - ./certs:/etc/slopemap/certs:ro
