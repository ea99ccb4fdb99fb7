"""The artificial dataset of METHOD §7: a rectified stereo rig driving through a synthetic street.

World frame of the simulator: the local ENU frame of the synthetic GPS
(x east, y north, z up, metres), origin on the road surface at the configured
origin; the road is the plane z = 0 and the left camera rides `mount_height_m`
above it. Camera frames follow METHOD §2 (x right, y down, z forward). The VO
frame is the frame-0 left camera, so the true VO -> ENU transform is the
frame-0 camera-to-world pose.
"""
