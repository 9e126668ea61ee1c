"""Planner service: state machine, lane following, gap keeping and intersection manoeuvres."""
