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
COPY pyproject.toml setup.py README.md ./
COPY common ./common
COPY services ./services
COPY rov ./rov
COPY planner ./planner
# Editable, as the README installs it: the planner's optional C accelerator is then built in place, next
# to the sources `python -m services.<name>` imports from /app. gcc is only needed for that build (without
# it the install still succeeds and the planner runs its pure-Python path).
RUN apt-get update && apt-get install -y --no-install-recommends gcc libc6-dev \
    && pip install --no-cache-dir -e . \
    && apt-get purge -y gcc libc6-dev && apt-get autoremove -y && rm -rf /var/lib/apt/lists/* build

# Scenario files, so `--scenario scenarios/<name>.yaml` works relative to the working directory.
COPY scenarios ./scenarios

RUN useradd --system --no-create-home --home-dir /app rov && mkdir -p /app/runs && chown rov /app/runs
USER rov
