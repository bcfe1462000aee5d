# ocu-sim OCU server.
#   docker build -t ocu-sim .
#   docker run --rm -p 8000:8000 -p 8001-8008:8001-8008 ocu-sim   # then open http://127.0.0.1:8000/
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    OCU_SIM_ARENAS=/app/arenas \
    OCU_WEB_DIR=/app/web \
    NUMBA_CACHE_DIR=/home/ocu/.cache/numba

RUN useradd --create-home --uid 10001 --shell /usr/sbin/nologin ocu
WORKDIR /app

# Install the package (dependencies from pyproject.toml) with the shipped arenas and web UI.
COPY pyproject.toml README.md LICENSE ./
COPY ocu_server ./ocu_server
COPY arenas ./arenas
COPY web ./web
RUN pip install . && chown -R ocu:ocu /app

USER ocu
# Compile the navigation kernels (numba) once at build time: the server starts without it.
RUN python -c "from ocu_server.nav.kernels import warm_up; print(f'numba kernels: {warm_up():.1f} s')"
# 8000: the OCU; 8001-8008: the robot-camera views (one viser server per watched session)
EXPOSE 8000 8001-8008

HEALTHCHECK --interval=30s --timeout=5s --start-period=30s --retries=3 \
    CMD ["python", "-c", "import sys, urllib.request; sys.exit(0 if urllib.request.urlopen('http://127.0.0.1:8000/api/health', timeout=4).status == 200 else 1)"]

# Inside the container the server must listen on all interfaces to be reachable via -p.
CMD ["ocu-sim", "serve", "--host", "0.0.0.0", "--port", "8000", "--camera-port", "8001"]
