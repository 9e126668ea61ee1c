# The main environment: lane, trackers (the DOLO model inside), planner and the tools.
FROM python:3.11-slim
WORKDIR /app
COPY pyproject.toml README.md ./
COPY shared shared
COPY services services
COPY tools tools
COPY dolo dolo
COPY models models
RUN pip install --no-cache-dir .
ENV PYTHONUNBUFFERED=1 DUCKIEFOLLOW_CONNECT=tcp/router:7447
CMD ["duckiefollow", "--help"]
