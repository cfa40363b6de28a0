# One image for every heliform role: the world, the flight controllers, the leader, the Zenoh
# router, the ground-station hub and the one-off tools. The role is the container's command
# (docker/compose.yaml, written by `heli-fleet compose`); HELIFORM_ROLE tells the health probe
# what to check. Build from the repository root:
#
#     docker build -f docker/Dockerfile -t heliform .     # online: python:3.11-slim and PyPI
#     docker/build-offline.sh                             # air-gapped: a Debian base and a wheelhouse
#
# BASE is any image with python3 (3.11 or newer) and its venv module. When the build context
# has docker/wheelhouse/ (docker/build-offline.sh makes it), every package, the build backend
# included, comes from there and nothing is downloaded; otherwise from PyPI. The packages are
# installed in a build stage, so the wheelhouse never reaches the image. docs/deploy.md has the
# rest (compose, volumes, swarm, several hosts).
ARG BASE=python:3.11-slim

FROM ${BASE} AS build
ENV PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PATH=/opt/heliform/venv/bin:$PATH
# A venv, not the base's own site-packages: Debian's Python refuses pip there (PEP 668), and
# the same /opt/heliform/venv then works on every base.
RUN python3 -m venv /opt/heliform/venv
WORKDIR /opt/heliform/src
# The dependencies first, in their own layer: it changes only with pyproject.toml. The
# wheelhouse is optional: `docker/wheelhous[e]` matches nothing when it is absent, and the
# listed pyproject.toml keeps the COPY from failing then.
COPY pyproject.toml docker/wheelhous[e] /tmp/wheelhouse/
RUN set -eu; \
    if ls /tmp/wheelhouse/*.whl >/dev/null 2>&1; then \
      echo "packages from the wheelhouse, no index"; \
      printf '[global]\nno-index = true\nfind-links = /tmp/wheelhouse\n' > /opt/heliform/venv/pip.conf; \
    else \
      echo "packages from PyPI"; \
    fi; \
    python -c 'import sys, tomllib; p = tomllib.load(open(sys.argv[1], "rb")); x = p["project"]["optional-dependencies"]; print(*p["project"]["dependencies"], *x["fast"], *x["plots"], *p["build-system"]["requires"], sep="\n")' \
      /tmp/wheelhouse/pyproject.toml > /tmp/requirements.txt; \
    pip install -r /tmp/requirements.txt
COPY README.md ./
COPY heliform ./heliform
COPY fcs ./fcs
COPY sitl ./sitl
COPY gcs_tools ./gcs_tools
RUN cp /tmp/wheelhouse/pyproject.toml ./ \
 && pip install --no-deps --no-build-isolation . \
 && rm -f /opt/heliform/venv/pip.conf \
 && python -c "import heliform, fcs, sitl, gcs_tools, zenoh, pymavlink, numba, matplotlib"

FROM ${BASE}
ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PATH=/opt/heliform/venv/bin:$PATH \
    NUMBA_CACHE_DIR=/opt/heliform/numba-cache \
    MPLCONFIGDIR=/tmp/matplotlib
# A non-root user; the mount points of the fleet file (read-only) and of the named volumes
# (params, runs) exist and belong to it, so fresh volumes are writable by it.
RUN useradd --create-home --uid 10001 --user-group heli \
 && mkdir -p /etc/heliform /var/lib/heliform/params /var/lib/heliform/runs /opt/heliform/numba-cache \
 && chown -R heli:heli /var/lib/heliform /opt/heliform/numba-cache
COPY --from=build /opt/heliform/venv /opt/heliform/venv

USER heli
# Compile the numba kernels into the image's cache (njit(cache=True), heliform/jit.py): a flight
# controller that compiled on its first start would keep the lockstep world waiting for seconds.
RUN heli-fleet warmup
WORKDIR /home/heli

# GCS (hub) 14550/udp, Zenoh router 7447/tcp, world HIL links 4560 + id - 1 (tcp).
EXPOSE 14550/udp 7447/tcp
HEALTHCHECK --interval=10s --timeout=10s --start-period=120s --retries=3 CMD ["python", "-m", "gcs_tools.fleet.health"]
CMD ["heli-fleet", "sim", "--scenario", "paper", "--out", "/home/heli/runs/paper"]
