# Parameters of the radist_ros monitor node (ROS 2 --params-file layout).
# `radist replay --params config/monitor.yaml` reads the same file, so node and replay agree.
# Units are in the names; descriptions, ranges: radist_ros/core/params.py or `ros2 param describe`.
/**:
  ros__parameters:
    max_tilt_deg: 15.0
    target_overlap: 0.7
    min_overlap: 0.45
    max_heading_change_deg: 25.0
    ground_altitude_m: 0.0
    max_pose_gap_s: 0.5
    max_pending_frames: 8
    feature_method: 'klt'
    max_features: 800
    max_features_photo: 16000
    contrast_clip: 3.0
    feature_scale: 0.0
    ratio_test: 0.8
    ransac_threshold_px: 6.0
    min_matches: 30
    robust_scale_px: 1.0
    window_pairs: 16
    refine_tolerance: 0.1
    refine_max_iterations: 4
    use_attitude: true
    attitude_accuracy_deg: 0.1
    straight_flight_sigma_deg: 0.2
    use_altitude: true
    altitude_accuracy_m: 1.0
    level_flight_sigma_rel: 0.01
    refine_adjustment: true
    refine_model: auto
    focal_sigma_rel: 0.0
    flight_adjustment_max_tracks: 15000
    focal_uncertainty_rel: 0.02
    compare_models: false
    attitude_check_factor: 3.0
    model_error_rel: 0.01
    model_error_corner_px: 0.25
    detect_p_value: 0.01
    detect_min_r2: 0.5
    detect_min_corner_px: 2.5
    detect_min_pairs: 3
    hysteresis_on: 2
    hysteresis_off: 3
    change_detection: true
    change_min_corner_px: 3.0
    change_false_alarms_per_1000: 0.5
    fx: 0.0
    fy: 0.0
    cx: 0.0
    cy: 0.0
    mount_xyzw: [0.0, 0.0, 0.0, 1.0]
    mount_xyz_m: [0.0, 0.0, 0.0]
