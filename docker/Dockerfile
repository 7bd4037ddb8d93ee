# The ftf-offboard supervisor. Build from the repository root:
#   docker build -f docker/Dockerfile -t ftf-offboard .
# Untested here: Docker does not run on the machine this project was built on.
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    OPENBLAS_NUM_THREADS=1 \
    MPLBACKEND=Agg

WORKDIR /app
COPY pyproject.toml README.md ./
COPY ftf_offboard ./ftf_offboard
RUN pip install --no-cache-dir .
COPY docker/formation.toml ./docker/formation.toml
COPY sitl/ardupilot_sitl_3.toml ./sitl/ardupilot_sitl_3.toml

ENTRYPOINT ["ftf-offboard"]
CMD ["check", "/app/docker/formation.toml"]
