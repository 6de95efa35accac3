# slopemap on the autonomy computer: `slopemap serve` as a non-root process. The image holds the
# service alone (the root pyproject.toml); the lab (simulator, demo, benchmarks) is not in it.
#
#   docker build -t slopemap:0.1.0 .
#   docker run --rm --network host --read-only --tmpfs /tmp \
#     -v $PWD/my.toml:/etc/slopemap/slopemap.toml:ro \
#     -v $PWD/deploy/zenoh/client.json5:/etc/slopemap/zenoh.json5:ro \
#     -e SLOPEMAP_KEYS__NS=truck1 slopemap:0.1.0
#
# Configuration: /etc/slopemap/slopemap.toml ($SLOPEMAP_CONFIG) names the zenoh config
# /etc/slopemap/zenoh.json5; mount either to replace it. SLOPEMAP_* variables and the flags of
# `slopemap serve` (arguments of `docker run`) override single values; set the namespace with
# SLOPEMAP_KEYS__NS rather than --ns, so that the healthcheck looks for the same keys.
# Certificates for the secure configs: mount them at /etc/slopemap/certs (deploy/README.md).
#
# BASE: an official Python slim image by default; any Debian-like image with python3 (3.11), its
# venv module and pip will do, e.g. a local one for an offline build (`make image-test` makes one).
ARG BASE=python:3.11.11-slim-bookworm
FROM ${BASE}

# One BLAS thread: the service's matrix products are (N, 3) by (3, 3) (levelling, placement), no
# faster on more threads, and OpenBLAS's idle threads spin between clouds, taking the cores that
# Patchwork++ and the compiled kernels run on. One thread computes each element whole at any
# count, so the bits are the same.
ENV OPENBLAS_NUM_THREADS=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    RUST_LOG=warn \
    SLOPEMAP_CONFIG=/etc/slopemap/slopemap.toml \
    NUMBA_CACHE_DIR=/var/cache/slopemap/numba \
    PATH=/opt/slopemap/bin:$PATH

WORKDIR /src
# The pinned dependencies first, in a layer of their own: it is rebuilt only when pyproject.toml
# changes, not with every change of the code. Then the service itself, without dependencies.
COPY pyproject.toml ./
RUN python3 -m venv /opt/slopemap \
    && python3 -c 'import tomllib; print("\n".join(tomllib.load(open("pyproject.toml", "rb"))["project"]["dependencies"]))' \
       > requirements.txt \
    && /opt/slopemap/bin/pip install --no-compile -r requirements.txt \
    && /opt/slopemap/bin/python -m compileall -q /opt/slopemap/lib
COPY README.md ./
COPY service ./service
# The kernels are compiled here, into the cache the service's user starts from: a cold start loads
# them instead of compiling. On a read-only root file system the service copies that cache to /tmp.
RUN /opt/slopemap/bin/pip install --no-deps . \
    && cd / && rm -rf /src \
    && useradd --system --uid 10001 --no-create-home --home-dir /nonexistent --shell /usr/sbin/nologin slopemap \
    && /opt/slopemap/bin/python -c 'from slopemap import compiled; print("kernels:", compiled.warm_up())' \
    && chown -R 10001:10001 /var/cache/slopemap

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
