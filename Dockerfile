# One image for every service in docker-compose.yml: the controller (etwrv-controller), the plant
# emulator (etwrv-emulator), the bus logger (python -m can.logger), the vcan set-up (ip) and the
# run's prepare/report steps (etwrv-compose-run).
#
#   docker build -t etwrv:local .                                   # public python base image
#   tools/build-base-image && \
#   docker build --build-arg BASE_IMAGE=etwrv-base:bookworm -t etwrv:local .   # no registry
#
# The base must be Debian-like with Python >= 3.11. python:3.11-slim has python3 and venv and
# gets iproute2 (the vcan service's `ip`) from apt below; tools/build-base-image puts python3,
# python3-venv, python3-pip and iproute2 into its debootstrap rootfs, so a build on it with
# `--build-arg PIP_NO_INDEX=1` and a filled wheelhouse needs no network at all.
ARG BASE_IMAGE=python:3.11-slim
FROM ${BASE_IMAGE}

ARG DEBIAN_FRONTEND=noninteractive
RUN set -eux; \
    need=""; \
    command -v ip >/dev/null 2>&1 || need="iproute2"; \
    python3 -c 'import venv, ensurepip' 2>/dev/null || need="$need python3 python3-venv python3-pip"; \
    if [ -n "$need" ]; then \
        apt-get update; \
        apt-get install -y --no-install-recommends $need; \
        rm -rf /var/lib/apt/lists/*; \
    fi; \
    python3 -c 'import sys; assert sys.version_info >= (3, 11), sys.version'

# A venv keeps pip away from the system Python (Debian's is externally managed, PEP 668).
RUN python3 -m venv /opt/etwrv
ENV PATH=/opt/etwrv/bin:$PATH \
    PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

# Optional local wheels (see wheelhouse/README.md); `--build-arg PIP_NO_INDEX=1` uses only them.
ARG PIP_NO_INDEX
COPY wheelhouse /wheelhouse
ENV PIP_FIND_LINKS=/wheelhouse

# Dependencies first, read from pyproject.toml (the one list), so a source change does not
# download numpy again.
WORKDIR /src
COPY pyproject.toml ./
RUN python3 -c "import tomllib; print('\n'.join(tomllib.load(open('pyproject.toml', 'rb'))['project']['dependencies']))" > /tmp/requirements.txt \
    && pip install -r /tmp/requirements.txt \
    && rm /tmp/requirements.txt

COPY README.md ./
COPY dbc ./dbc
COPY etwrv_can ./etwrv_can
COPY firmware_py ./firmware_py
COPY plant_emulator ./plant_emulator
COPY etwrv ./etwrv
# The two one-shot steps around a compose run (prepare / report), see docker-compose.yml.
COPY tools/compose_run.py /opt/etwrv/bin/etwrv-compose-run
RUN pip install --no-deps . \
    && cd / && rm -rf /src \
    && chmod 755 /opt/etwrv/bin/etwrv-compose-run \
    && python -c "from etwrv_can.dbc import dbc_path; dbc_path()" \
    && mkdir -p /runs

WORKDIR /runs
CMD ["etwrv", "--help"]
