"""Missions: plan format, plan -> MAVLink mission items, ground-station executor, MCAP logging."""
