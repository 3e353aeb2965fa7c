# Radial distortion estimate over the monitor's window of keyframe pairs.
#
# kappa1 convention (paper, Duan et al. 2017 eq. 1-2): correction model
#   x_ideal = x_dist * (1 + kappa1 * r_dist^2), normalized coordinates (x = (u - cx) / fx),
#   origin at the principal point; dimensionless; positive = barrel.
# k1_opencv: OpenCV / ROS plumb_bob forward model x_dist = x_ideal * (1 + k1 r_ideal^2),
#   least-squares fitted to the total kappa1 over the image (roughly -kappa1).

std_msgs/Header header
float64 kappa1                      # best estimate (residual to the CameraInfo calibration):
                                    #   inverse-variance mean of kappa1_phi and kappa1_bz
float64 kappa1_std                  # 1-sigma standard error
float64 kappa1_phi                  # from the phi trend (eq. 10-11)
float64 kappa1_phi_std
float64 kappa1_bz                   # from the chained b_z parabola (eq. 10-11), NaN if no strip
                                    #   of the window has two pairs
float64 kappa1_bz_std
float64 kappa1_total                # prior calibration + residual, paper convention
float64 k1_opencv
float64 corner_distortion_px        # kappa1 r^3 f at the farthest image corner, px
string method                       # trends used / phi reference / b_z reference, e.g.
                                    #   phi_trend+bz_trend/attitude_reference/level_flight,
                                    #   phi_trend+bz_trend/straight_flight/altitude_reference
string attitude_reason              # why the attitude reference was or was not used
string altitude_reason              # why the pose altitude was or was not the b_z reference
uint32 frames_in_window
uint32 pairs_in_window
float64 phi_slope                   # d(phi)_n / dB_n, rad per normalized baseline (= -2 kappa1_phi)
float64 p_value                     # two-sided t-test of kappa1 (the best estimate) against 0
float64 trend_r2                    # share of the per-pair variation the trends explain
bool bz_agrees                      # b_z curvature does not contradict the phi trend: same
                                    #   sign, or one of them within 2 sigma of zero
bool detected                       # debounced verdict (hysteresis)
string[] test_failed                # this window's test: what did not hold, and last what it
                                    #   rested on (empty when it passed)
