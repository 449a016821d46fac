"""Gimbal / IMU hardware: transports (serial, HID), protocol codecs, the motion monitor."""
