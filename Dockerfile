# One image for every jitterloop service, the Zenoh router included
# (`jitterloop service router`): compose.yaml runs the reference experiment
# from it. No zenohd image is needed.
#
#   docker build -t jitterloop .
#   docker run --rm jitterloop --help
FROM python:3.11-slim

# CI=1 keeps Rerun's analytics off; unbuffered output reaches `docker compose logs` at once.
ENV CI=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

# Only what the package is built from (no recordings, no .git in the image).
# README.m[d] is a pattern so that the build does not fail while the README is missing.
COPY pyproject.toml README.m[d] __init__.py __main__.py /src/
COPY protocol/ /src/protocol/
COPY plant/ /src/plant/
COPY services/ /src/services/
COPY analysis/ /src/analysis/
RUN pip install /src && rm -rf /src

# Services write nothing here; recordings go to the recorder's `out`
# (/recordings in compose/jitterloop.toml, a named volume in compose.yaml).
WORKDIR /work
ENTRYPOINT ["jitterloop"]
CMD ["--help"]
