# The sim's own environment: gym-duckietown pins numpy 1.23 and pyglet 1.5,
# which clash with the main one. Renders headless through EGL and Mesa.
FROM python:3.11-slim
RUN apt-get update && apt-get install -y --no-install-recommends \
        libegl1 libegl-mesa0 libgl1-mesa-dri libglu1-mesa libglib2.0-0 gcc g++ \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /app
COPY requirements/sim.txt requirements/sim.txt
RUN pip install --no-cache-dir -r requirements/sim.txt
COPY shared shared
COPY services/__init__.py services/__init__.py
COPY services/sim services/sim
ENV PYTHONUNBUFFERED=1 DUCKIEFOLLOW_CONNECT=tcp/router:7447
CMD ["python", "-m", "services.sim"]
