"""radist_ros: in-flight radial distortion monitoring for UAV cameras (Duan et al. 2017)."""
