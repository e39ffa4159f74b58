# lopf configuration: every key with its default. A config file needs only the keys it changes.
source:
  sensor: vlp16  # model of raw Velodyne packets (pcap, VelodyneScan, UDP): vlp16 | puck-hires | vlp32c | hdl32e
  return_mode: both  # returns kept from dual-return streams: both (identical pairs once) | strongest | last
  rate_hz: 10.0  # frame rate of folders whose file names carry no time stamp
  data_port: 2368  # UDP port of Velodyne data packets
  position_port: 8308  # UDP port of Velodyne position packets
roi:
  min_range_m: 0.4  # closer points are dropped (the robot itself)
  max_range_m: 25.0  # farther points are dropped
  max_height_m: 2.4  # points higher above the ground plane are dropped
ground:
  distance_m: 0.12  # RANSAC inlier distance to the plane
  distance_per_m: 0.008  # the inlier distance grows by this per metre of range
  iterations: 50  # RANSAC hypotheses per frame
  sample: 2000  # candidate points each hypothesis is scored on
  candidate_range_m: 15.0  # the plane is fitted on points within this range
  below_sensor_m: 0.3  # ... and at least this far below the sensor
  prior_band_m: 0.3  # with last frame's plane, candidates lie within this of it
  max_tilt_deg: 25.0  # a plane tilted more from the sensor's z is rejected
outliers:
  enabled: true  # statistical outlier removal on the non-ground points
  neighbours: 3  # m: mean distance to the m nearest neighbours
  std_ratio: 1.0  # outlier when that mean exceeds mu + std_ratio sigma
  relative: true  # divide that mean by the scan's spacing at the point's range
clustering:
  tolerance_m: 0.25  # Euclidean clustering: points closer than this connect
  tolerance_per_m: 0.04  # ... or closer than this times their range
  neighbours: auto  # neighbour search: scan order (ring x azimuth, O(N)) when rings are known, else k-d tree
  dpmeans_lambda_m: 0.45  # dp-means splits clusters wider than one person
  split_min_width_m: 0.7  # only clusters at least this wide are split
  min_points: 10  # smaller clusters are dropped
  max_points: 4096  # larger clusters are dropped
  min_height_m: 0.3  # cluster box height range
  max_height_m: 2.3
  max_width_m: 1.2  # largest horizontal extent of a cluster box
  min_top_m: 0.6  # a cluster's top stands at least this high above the ground (a person's, seen at any range)
  min_thickness_m: 0.012  # clusters of 30 points or more whose horizontal section lies closer than this (RMS) to a line are walls or panels, not bodies
classifier:
  checkpoint: ''  # CNN checkpoint file; empty: the one shipped with lopf
  threshold: 0.5  # person when the CNN's person probability exceeds this
  grid: [8, 8, 4]  # the checkpoint's f5 voxel grid must be this
  threads: 1  # torch threads
viz:
  color_by: height  # point colours in rerun
  point_radius_m: 0.02  # point size in rerun
