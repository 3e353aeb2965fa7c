# Dependent relative orientation of one keyframe pair (Duan et al. 2017, Sec. II-B).
# Frame: the left camera's photogrammetric frame (x right, y up, z backwards), rotated about the
# principal point so the baseline runs along +x. Lengths normalized by the focal length
# (f = 1): b_x is the image-scale baseline, base / height. Angles in radians,
# R = R_phi(y) R_omega(x) R_kappa(z), phi clockwise, omega and kappa anticlockwise.

std_msgs/Header header              # stamp = right image stamp
builtin_interfaces/Time stamp_left
builtin_interfaces/Time stamp_right
uint32 strip_id
uint32 index_in_strip
float64 b_x
float64 b_y
float64 b_z
float64 phi
float64 omega
float64 kappa
uint32 inliers
float64 residual_rms_px             # coplanarity residual as vertical parallax, pixels
float64 kappa1_applied              # kappa1 (paper convention) the points were corrected with
