"""Limits, the setpoint supervisor, watchdogs, e-stop and the cautery interlock. Imports nothing of ours."""
