# One image for all four rov-autonomy services (Verdandi, Njord, Frigg, VSLAM feed). It has no
# entrypoint: docker-compose.yml picks the service with `command: ["python", "-m", "services.<name>", ...]`.
#
#   docker build -t rov-autonomy:local .
#   docker run --rm rov-autonomy:local rov schema scenario
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

WORKDIR /app

# Copy the package explicitly rather than `COPY . .`: without a .dockerignore that would also pull in a
# local .venv, .git and old runs/.
COPY pyproject.toml README.md ./
COPY common ./common
COPY services ./services
RUN pip install --no-cache-dir . \
    && rm -rf build ./*.egg-info

# Scenario files, so `--scenario scenarios/<name>.yaml` works relative to the working directory.
COPY scenarios ./scenarios

RUN useradd --system --no-create-home --home-dir /app rov && mkdir -p /app/runs && chown rov /app/runs
USER rov
