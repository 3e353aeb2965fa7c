# Overrides for replaying survey photos (radist import-images) rather than video-rate frames:
# photos overlap 60-70 % forward instead of 85-95 %, so fewer keypoints fall in the shared
# area; offline there is no latency budget, so extract more of them. Use with
#   radist replay BAG --params config/survey_photos.yaml
# (parameters not named here keep the defaults of config/monitor.yaml).
/**:
  ros__parameters:
    max_features: 3000
