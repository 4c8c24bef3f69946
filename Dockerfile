# dvs demonstrator: one process = engine thread + viser view + FastAPI REST.
#
#   docker build -t dvs .
#   docker run --rm -p 8080:8080 -p 8000:8000 dvs
#
# Ports:  8080  viser browser view   (open http://localhost:8080)
#         8000  REST API             (OpenAPI docs at http://localhost:8000/docs)
# Extra arguments go to `dvs serve`, e.g.  docker run ... dvs dvs serve --host 0.0.0.0 --scenario paper-fig2-arm
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    NUMBA_CACHE_DIR=/tmp/numba-cache \
    MPLCONFIGDIR=/tmp/matplotlib

# OpenCV (headless) still links against GLib.
RUN apt-get update \
    && apt-get install -y --no-install-recommends libglib2.0-0 \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /opt/dvs
COPY pyproject.toml README.md ./
COPY dvs_core ./dvs_core
COPY app ./app
COPY assets ./assets
# Editable install: dvs_core finds its scenario files in /opt/dvs/assets next to the package.
RUN pip install -e . \
    && useradd --create-home dvs
USER dvs

EXPOSE 8080 8000
STOPSIGNAL SIGTERM
CMD ["dvs", "serve", "--host", "0.0.0.0"]
