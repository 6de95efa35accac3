# slopemap on the autonomy computer: `slopemap serve` as a non-root process.
#
#   docker build -t slopemap:0.1.0 .
#   docker run --rm --network host \
#     -v $PWD/my.toml:/etc/slopemap/slopemap.toml:ro \
#     -v $PWD/deploy/zenoh/client.json5:/etc/slopemap/zenoh.json5:ro \
#     -e SLOPEMAP_KEYS__NS=truck1 slopemap:0.1.0
#
# Configuration: /etc/slopemap/slopemap.toml ($SLOPEMAP_CONFIG) names the zenoh config
# /etc/slopemap/zenoh.json5; mount either to replace it. SLOPEMAP_* variables and the flags of
# `slopemap serve` (arguments of `docker run`) override single values; set the namespace with
# SLOPEMAP_KEYS__NS rather than --ns, so that the healthcheck looks for the same keys.
# Certificates for the secure configs: mount them at /etc/slopemap/certs (deploy/README.md).
FROM python:3.11.11-slim-bookworm

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    RUST_LOG=warn \
    SLOPEMAP_CONFIG=/etc/slopemap/slopemap.toml

WORKDIR /src
# The same pinned set as `make install`: pyproject.toml pins every dependency with ==.
COPY pyproject.toml README.md ./
COPY service ./service
RUN pip install . \
    && rm -rf /src \
    && useradd --system --uid 10001 --no-create-home --home-dir /nonexistent --shell /usr/sbin/nologin slopemap

COPY deploy/slopemap.toml /etc/slopemap/slopemap.toml
COPY deploy/zenoh/client.json5 /etc/slopemap/zenoh.json5

WORKDIR /
USER 10001:10001

# Healthy while the service's liveliness token {ns}/slope_map/alive is seen; the command reads
# the same configuration (and namespace) as serve. Give the first clouds time at start.
HEALTHCHECK --interval=15s --timeout=10s --start-period=30s --retries=3 \
    CMD ["slopemap", "health", "--timeout", "5"]

# serve stops cleanly on SIGTERM: the token goes, the session closes.
STOPSIGNAL SIGTERM
ENTRYPOINT ["slopemap", "serve"]
