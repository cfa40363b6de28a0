# One image for every heliform role: the world, the flight controllers, the leader, the Zenoh
# router, the ground-station hub and the one-off tools. The role is the container's command
# (docker/compose.yaml, written by `heli-fleet compose`); HELIFORM_ROLE tells the health probe
# what to check. Build from the repository root:
#
#     docker build -f docker/Dockerfile -t heliform .
#
# docs/deploy.md has the rest (compose, volumes, multi-host).
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    NUMBA_CACHE_DIR=/opt/heliform/numba-cache \
    MPLCONFIGDIR=/tmp/matplotlib

# A non-root user; the mount points of the fleet file (read-only) and of the named volumes
# (params, runs) exist and belong to it, so fresh volumes are writable by it.
RUN useradd --create-home --uid 10001 --user-group heli \
 && mkdir -p /etc/heliform /var/lib/heliform/params /var/lib/heliform/runs /opt/heliform/numba-cache \
 && chown -R heli:heli /var/lib/heliform /opt/heliform/numba-cache

WORKDIR /opt/heliform/src
COPY pyproject.toml README.md ./
COPY heliform ./heliform
COPY fcs ./fcs
COPY sitl ./sitl
COPY gcs_tools ./gcs_tools
RUN pip install '.[fast,plots]' \
 && rm -rf build ./*.egg-info \
 && python -c "import heliform, fcs, sitl, gcs_tools, zenoh, pymavlink, numba"

USER heli
# Compile the numba kernels into the image's cache: a flight controller that compiled on its
# first start would keep the lockstep world waiting for seconds.
RUN heli-fleet warmup
WORKDIR /home/heli

# GCS (hub) 14550/udp, Zenoh router 7447/tcp, world HIL links 4560 + id - 1 (tcp).
EXPOSE 14550/udp 7447/tcp
HEALTHCHECK --interval=10s --timeout=10s --start-period=120s --retries=3 CMD ["python", "-m", "gcs_tools.fleet.health"]
CMD ["heli-fleet", "sim", "--scenario", "paper", "--out", "/home/heli/runs/paper"]
