"""Synthetic forest world with ground truth (issue 3).

Procedural saplings (:mod:`.sapling`), a plot with terrain, mature trees and clutter (:mod:`.plot`), a
handheld device walk (:mod:`.walk`), ray-cast sensors — cameras (:mod:`.camera`), LiDAR and TLS
(:mod:`.lidar`), GNSS (:mod:`.gnss`) — a drifting SLAM output (:mod:`.odometry`), and the writer of the
lab's on-disk layout (:func:`.world.synthesize`). Nothing here imports the stages it is used to test.
"""
