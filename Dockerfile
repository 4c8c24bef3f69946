# dvs demonstrator: one process = engine thread + viser view + FastAPI REST.
#
#   docker build -t dvs .
#   docker run --rm -p 8080:8080 -p 8000:8000 dvs
#
# Ports:  8080  viser browser view   (open http://localhost:8080)
#         8000  REST API             (OpenAPI docs at http://localhost:8000/docs)
# Extra arguments go to `dvs serve`, e.g.  docker run ... dvs dvs serve --host 0.0.0.0 --scenario paper-fig2-arm
#
# For a class: inside the container the machine's own addresses are the container's, so name the
# host's (the ones the students type) and set a token:
#   docker run --rm -p 8080:8080 -p 8000:8000 -e DVS_ALLOW_HOSTS=192.168.1.5,laptop.local \
#       -e DVS_TOKEN=... dvs
# The lecturer opens http://192.168.1.5:8080/?key=<the token> and drives; the class watches.
# Scripted runs and comparisons are kept in /data (a volume): name it to keep them across containers,
#   docker run ... -v dvs-data:/data dvs
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    NUMBA_CACHE_DIR=/tmp/numba-cache \
    MPLCONFIGDIR=/tmp/matplotlib \
    XDG_DATA_HOME=/data

# OpenCV (headless) still links against GLib.
RUN apt-get update \
    && apt-get install -y --no-install-recommends libglib2.0-0 \
    && rm -rf /var/lib/apt/lists/*

# A regular (not editable) install, as from the wheel: the scenarios, lessons and textures of assets/
# are installed with the package (dvs_core.assets), and the sources are removed afterwards.
COPY pyproject.toml README.md /tmp/dvs-src/
COPY dvs_core /tmp/dvs-src/dvs_core
COPY app /tmp/dvs-src/app
COPY assets /tmp/dvs-src/assets
RUN pip install /tmp/dvs-src \
    && rm -rf /tmp/dvs-src \
    && useradd --create-home dvs \
    && mkdir -p /data/dvs && chown -R dvs /data
WORKDIR /home/dvs
USER dvs
VOLUME /data

EXPOSE 8080 8000
STOPSIGNAL SIGTERM
CMD ["dvs", "serve", "--host", "0.0.0.0"]
