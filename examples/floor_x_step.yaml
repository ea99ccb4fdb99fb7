# The reference study's grid in small: zero-disparity floor (libviso2's original 1.0 px vs the
# corrected 0.01 px) x key-frame step, on a synthetic drive with a known truth and a simulated
# 1 Hz GPS log, and on KITTI odometry 06 (frames 0-50, ground-truth poses).
#
#   geovo experiment examples/floor_x_step.yaml --workers 2 --out results/floor_x_step
#   geovo report results/floor_x_step
#
# Relative paths are relative to this file; ${GEOVO_DATA} defaults to ../shared/data.
name: floor_x_step
task: vo
datasets:
  - name: simdrive
    # Generated once into <out>/_datasets/simdrive (geovo.sim.drive), reused on --resume.
    synthetic:
      seed: 3
      # 100 m starting in a turn (first GPS intervals not collinear), 10 s at 25 Hz.
      motion: {kind: turns, length_m: 100.0, speed_kmh: 36.0, speed_variation: 0.3}
  - name: kitti06
    path: ${GEOVO_DATA}/kitti-odometry/06
    # ground truth is read from the dataset itself (poses.txt)
axes:
  disparity_floor_px: [1.0, 0.01]
  frame_step: [1, 2, 3]
fixed:
  # the study's clamp: geovo's default "signed" keeps far points' inverse depth with its
  # sign, and the floor then has no effect
  floor_policy: clamp
evaluation:
  gps: true            # METHOD §3-5 where a GPS log exists (the synthetic drive)
  ground_truth: true   # APE/RPE/KITTI segments where poses exist (both datasets)
