# lopf configuration: every key with its default. A config file needs only the keys it changes.
source:
  sensor: vlp16  # model of raw Velodyne packets (pcap, VelodyneScan, UDP): vlp16 | puck-hires | vlp32c | hdl32e
  return_mode: both  # returns kept from dual-return streams: both (identical pairs once) | strongest | last
  rate_hz: 10.0  # frame rate of folders whose file names carry no time stamp
  data_port: 2368  # UDP port of Velodyne data packets
  position_port: 8308  # UDP port of Velodyne position packets
viz:
  color_by: height  # point colours in rerun
  point_radius_m: 0.02  # point size in rerun
