# slung: one camera's detection of the load's square marker.
# corners_px holds (u, v) of the four corners in OpenCV's IPPE_SQUARE order:
# (-s/2, s/2), (s/2, s/2), (s/2, -s/2), (-s/2, -s/2) in the marker frame.
# timestamp_sample is the capture time: the estimator fuses by it, not by arrival.
uint64 timestamp
uint64 timestamp_sample
uint8 drone_id
uint8 camera_id
uint16 marker_id
float32[8] corners_px
