"""
Bags and messages without ROS: conversion to numpy, reading and writing with rosbags, salvage.

Imports rosbags (and mcap), never rclpy. The public API is the modules below; none is imported
until used.
"""

__all__ = [
    'messages',  # rclpy and rosbags messages alike <-> numpy and core records (attributes only)
    'io',        # ROS 1 and ROS 2 (sqlite3, mcap) bags with rosbags: read, write, results bag
    'salvage',   # what is left of a cut-off recording (mcap without footer, short sqlite3)
]
