"""Sensor models fed from the rigid-body state: IMU, magnetometer, barometer, GPS.

Each model draws from its own seeded random stream, so switching one sensor's fault on or off
never changes another sensor's noise, and a flight is identical at every speed factor.
"""
