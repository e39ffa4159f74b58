# lopf configuration: every key with its default. A config file needs only the keys it changes.
source:
  sensor: vlp16  # model of raw Velodyne packets (pcap, VelodyneScan, UDP): vlp16 | puck-hires | vlp32c | hdl32e
  return_mode: both  # returns kept from dual-return streams: both (identical pairs once) | strongest | last
  rate_hz: 10.0  # frame rate of folders whose file names carry no time stamp
  data_port: 2368  # UDP port of Velodyne data packets
  position_port: 8308  # UDP port of Velodyne position packets
roi:
  min_range_m: 0.4  # closer points are dropped (the robot itself)
  max_range_m: 32.0  # farther points are dropped (a VLP-16 puts two rings on a person out to about 30 m)
  max_height_m: 2.4  # points higher above the ground plane are dropped
ground:
  distance_m: 0.12  # RANSAC inlier distance to the plane
  distance_per_m: 0.008  # the inlier distance grows by this per metre of range
  iterations: 50  # RANSAC hypotheses per frame
  sample: 2000  # candidate points each hypothesis is scored on
  candidate_range_m: 15.0  # the plane is fitted on points within this range
  below_sensor_m: 0.3  # ... and at least this far below the sensor
  prior_band_m: 0.3  # with last frame's plane, half the hypotheses come from within this of it
  max_tilt_deg: 25.0  # a plane tilted more from the sensor's z is rejected
  cell_m: 0.25  # candidates lie in squares of this size on the ground ...
  flat_m: 0.15  # ... whose points, at any height, span less than this in z (walls, boxes and bushes do not; indoors the walls' lower rings outnumbered the floor and drew the plane 0.4-0.5 m up; 0: any square)
  below_m: 0.25  # a hypothesis is scored by its inliers less, for each candidate ...
  below_weight: 10.0  # ... this far below it, this many (the ground is the lowest surface: only noise lies under it)
  low_share: 0.25  # half the hypotheses come from this lowest share of the candidates
outliers:
  enabled: true  # statistical outlier removal on the non-ground points
  neighbours: 3  # m: mean distance to the m nearest neighbours
  std_ratio: 1.0  # outlier when that mean exceeds mu + std_ratio sigma
  relative: true  # divide that mean by the scan's spacing at the point's range
  max_range_m: 10.0  # farther points are all kept: there a person's rings hold a few points each, too few for the statistic, which took half of every body beyond 15 m (0: every point is tested, the paper)
clustering:
  tolerance_m: 0.25  # Euclidean clustering: points closer than this connect
  tolerance_per_m: 0.04  # ... or closer than this times their range
  neighbours: auto  # neighbour search: scan order (ring x azimuth, O(N)) when rings are known, else k-d tree
  dpmeans_lambda_m: 0.45  # dp-means splits clusters wider than one person
  split_min_width_m: 0.7  # only clusters at least this wide are split
  dpmeans_merge_m: 0.38  # dp-means centres closer than this are one person cut in two (two people's centres stand a body's width apart; 0: never merged)
  join_m: 0.0  # clusters whose centres stand closer than this on the ground are one body cut in two (legs below torso, a split that left two pieces side by side) and are joined, where the whole still fits the size limits (0: never joined; 0.38 measured)
  min_points: 10  # smaller clusters are dropped
  max_points: 4096  # larger clusters are dropped
  min_height_m: 0.3  # cluster box height range
  max_height_m: 2.3
  max_width_m: 1.2  # largest horizontal extent of a cluster box
  min_top_m: 0.6  # a cluster's top stands at least this high above the ground (a person's, seen at any range)
  max_top_m: 2.2  # a cluster's top stands at most this high above the ground (taller: a pole, a tree or a wall that the region of interest cut, not a person)
  min_thickness_m: 0.012  # clusters of 30 points or more whose horizontal section lies closer than this (RMS) to a line are walls or panels, not bodies
  retry_factor: 0.6  # a cluster too large (over twice max_points) or too wide (for two people side by side) to hold people is clustered again with both tolerances times this (0: such a cluster is dropped whole): a person who stands beside a wall joins it at the full tolerance. The pieces are filtered and scored as any cluster, but are no person detections: only the target's track may take them, so the target beside a wall stays tracked while the wall's door frames and corners start no track
classifier:
  checkpoint: ''  # CNN checkpoint file; empty: the one shipped with lopf
  threshold: 0.5  # person when the CNN's person probability exceeds this
  grid: [8, 8, 4]  # the checkpoint's f5 voxel grid must be this
  threads: 1  # torch threads
  min_visible_fraction: 0.4  # a cluster shorter than this share of what the sensor would show of a person `visible_height_m` tall standing at its range (its beams' reach above and below at that range, less one gap between beams) is no person, whatever the CNN says: a box, a chair back or a table edge at 3 m shows 0.4 m where a person shows 1.3 m. It stays a candidate cluster (a weak one may keep a track alive) (0: off)
  visible_height_m: 1.5  # ... (m)
odometry:
  mode: auto  # sensor poses: auto (the source's when it has them, else fixed) | none (fixed) | truth | kiss_icp | poses (a file)
  poses_file: ''  # mode poses: a TUM (stamp x y z qx qy qz qw) or KITTI (3x4) poses file
  voxel_size_m: 0.5  # kiss_icp: voxel size of its map
  max_points_per_voxel: 20  # kiss_icp: points its map keeps in a voxel (fewer: a registration costs less; configs/outdoor.yaml keeps 5)
  min_range_m: 0.8  # kiss_icp: closer points are not registered (the robot)
  max_range_m: 30.0  # kiss_icp: farther points are not registered (keep it within roi.max_range_m: beyond it the detector tells no ground, and a VLP-16's -1° ring meets open ground about 50 m out; 60 m: 2-3 m drift over campus-follow's 3 minutes instead of 1.2-1.3 m)
  deskew: true  # kiss_icp: undo the motion within a sweep, to its first point (the frame's stamp), with the mean motion of the last three frames (needs per-point times)
  ground: drop  # kiss_icp: register the points the detector calls ground (keep) or not (drop): a spinning LiDAR's rings on the ground move with it, so they hold the estimate back (outdoors, where they are most of a scan, KISS-ICP saw half the distance driven)
  drop_people: false  # kiss_icp: leave the points of the people the detector found out of the registration (they move, and a person close by is a large share of a scan; off: on the simulated suite it did not help)
  level: true  # kiss_icp: level each part of a sweep by the ground under it before registering (a legged robot's roll and pitch change by degrees within a sweep, which registration cannot follow)
  min_points: 300  # kiss_icp: a frame with fewer points is a failed frame
  max_jump_m: 2.0  # kiss_icp: a frame whose pose is this far from the motion so far is a failed frame (a gross check: KISS-ICP's single-frame steps are noisy by up to 0.3 m, and a restart keeps its error)
  max_speed_mps: 10.0  # kiss_icp: a frame whose pose moved faster than this from the last one is a failed frame (no robot can; without it, accepted jumps add up, each within max_jump_m of the motion so far)
  max_turn_radps: 10.0  # kiss_icp: a frame whose pose turned faster than this from the last one is a failed frame
  background: null  # kiss_icp: register in a separate process, off the frame loop; a frame's pose is then predicted from the last registered ones (default: on in lopf live, off elsewhere, where results must repeat)
tracking:
  filter: ukf  # a filter per person: ukf | pf (particle filter)
  motion: cv  # ukf motion model: cv (constant velocity) | ct (coordinated turn)
  accel_noise_mps2: 1.5  # process noise: a person's random acceleration
  turn_noise_radps2: 1.0  # ct: random turn acceleration
  measurement_noise_m: 0.1  # noise of a cluster centroid as a person's position
  centre_offset_m: 0.0  # a person's position: the cluster's centroid moved this far away from the sensor on the ground (a LiDAR sees the near side of a body only, whose points' centroid lies about 0.08 m nearer than the body's centre; 0: the centroid, as the paper)
  particles: 300  # pf: particles per person
  appearance_sigma: 0.25  # pf: spread of the Hellinger distance of a good fit
  appearance_weight: 1.0  # pf: weight of appearance in the association cost
  gate_chi2: 9.21  # association gate on the squared Mahalanobis distance (99%)
  weak_gate_chi2: 5.99  # ... for weak clusters (95%)
  max_gate_m: 1.5  # and never farther than this
  cost: mahalanobis  # association cost: the squared Mahalanobis distance, or the negative log-likelihood (that plus ln |S| / |R|, at most half the gate: an uncertain track, coasting, pays for its spread and no longer takes from a confident one a detection both could explain, yet can still take its own person back)
  cascade: confirmed  # association in stages: none (one assignment over all tracks), confirmed (confirmed tracks first, then lost and tentative ones take what is left), tracked (confirmed and lost tracks first, then tentative ones): a track born a few frames ago, with its wide gate, no longer takes from an established one a person that steps out of the established track's gate
  own_chi2: 2.0  # a detection this close (squared Mahalanobis) to one confirmed track and no other is that track's alone: another track does not take it, however the rest is assigned (0: off)
  hidden_cost: 6.0  # a track whose prediction lies behind a confirmed track's (seen from the sensor) pays this much more to take the one cluster in the gate of the track in front: the one in front is the one seen (0: off)
  weak_score: 0.1  # clusters above this person probability may keep a confirmed track alive (1: never)
  fragment_ratio: 0.0  # a detection within fragment_m of one a confirmed track took, with fewer than this share of its points, is a piece of that person: it starts no track (0: off, the default: a person half hidden behind another looks the same)
  fragment_m: 0.5  # ... (the distance between the two centroids)
  twin_m: 0.6  # a person detection no track took, this close to a confirmed track's prediction, is that person (a piece of a split cluster, or a step past the gate): it starts no track, and a track that took nothing takes it (0: off)
  confirm_hits: 3  # a tentative track is confirmed after this many detections
  tentative_timeout_s: 0.3  # a tentative track not seen for this long is removed
  lost_after_s: 0.35  # a confirmed track not seen for this long is lost
  remove_after_s: 3.0  # a lost track not seen for this long is removed
  max_predict_s: 1.0  # a gap between frames longer than this is predicted as this
  max_tracks: 64  # at most this many tracks (a frame full of detections)
target:
  select: auto  # auto (nearest person ahead) | position (target.at) | id (target.id)
  at: null  # position: x, y in the first sensor frame (m)
  id: null  # id: the track id to follow
  select_radius_m: 1.0  # position: the person must be this close to the point
  grab_range_m: 3.0  # auto: the person must be this close ...
  grab_bearing_deg: 45.0  # ... and this far off the sensor's x axis at most
  grab_bearing_weight: 1.0  # ... the nearest such, each distance times 1 + this x bearing / grab_bearing_deg (0: the nearest)
  gate_m: 1.0  # the target's track must stay this close to its smoothed prediction
  gate_growth_mps: 0.8  # while lost, the gate grows this much per second ...
  max_gate_m: 4.0  # ... up to this; then the whole scene is searched
  coast_s: 1.0  # while lost, the gate's centre moves on with the target's last velocity this long, then stays
  reacquired_s: 1.0  # the state stays 'reacquired' this long after a recapture
  reid_threshold: 0.0  # the re-identifier's decision value a candidate must exceed
  reid_other_margin: 1.0  # ... by this much more for a person seen beside the target while it was tracked
  reid_relax: 1.0  # a newcomer this far below the threshold, and this far above every other candidate ...
  relaxed_after_s: 0.5  # ... on average over this long, is taken back too
  reid_reject: 2.0  # the target's own track coming back is refused this far below the threshold ...
  reid_reject_frames: 5  # ... and, refused this many frames running, is someone else
  reid_swap_margin: 1.0  # the own track coming back beside someone who passed close by while the target was lost is not taken while another track in the gate scores above the threshold and this much higher (the two may have swapped where they met); that track is taken instead, by the bar of the re-identifier's recapture (0: never)
  alone_return_s: 2.0  # the target's own track, back within this long with nobody else near it since it was lost, is taken back without the re-identifier (no one it could have swapped onto); so is a track born inside the gate up to 0.5 s before the loss or since (the target's track started anew: a person who turned on the spot)
  births_in_gate: true  # while lost, a track born inside the gate up to 0.5 s before the loss or since stays inside it for the re-identifier wherever it walks (the gate's centre coasts on the target's last velocity, the wrong way when they turned hidden, and the person outwalks its growth)
  other_min_m: 0.5  # a confirmed track seen this far from the target's at least once, while it is tracked, is someone else (nearer: perhaps a second track on the target itself)
  confident_separation_m: 1.0  # re-identifier samples only while nobody else is this close to the target
  encounter_m: 0.0  # someone who comes this close to the tracked target may have swapped tracks with them ... (0, the default: never checked; the paper consults the re-identifier only while the target is lost, and this check consults it while the target is tracked, e.g. 0.5)
  encounter_apart_m: 0.8  # ... once the two stand this far apart again ...
  encounter_frames: 3  # ... the re-identifier's verdicts on both over this many frames ...
  encounter_margin: 1.0  # ... move the target to the other track if its mean verdict is this much higher
  encounter_window_s: 3.0  # ... within this long of the encounter
  merge_m: 0.35  # another person's track that took nothing this close to the target's (their clusters merged) starts a check of the split ... (0: never checked)
  merge_seen_m: 0.35  # ... and so does one that took a detection this close (two clusters side by side can be handed over crosswise too; 0: only tracks that took nothing)
  merge_apart_m: 0.5  # ... once that track, or one born since, stands this far apart ...
  merge_margin_m: 0.5  # ... the pairing of the two tracks with the two people's motion before the merge that fits this much better (summed distances) decides which is the target ...
  merge_window_s: 3.0  # ... within this long of the merge
  smooth_accel_noise_mps2: 1.0  # smoothed trajectory: random acceleration
  smooth_measurement_noise_m: 0.08  # smoothed trajectory: position noise
reid:
  enabled: true  # the online RBF-SVM re-identifier (when off: the position gate only)
  retrain_s: 30.0  # retrained this often (paper: 30 s) ...
  min_interval_s: 3.0  # ... and when a new person is seen or the target is lost with samples the model has not learnt, at most this often
  min_positive: 15  # first trained once the target has given this many samples
  max_samples: 300  # latest samples kept, of the target and of other people each
  sample_every_s: 0.2  # one sample per this much time
  shipped_weight: 0.5  # weight of the shipped negatives against seen people
  C: 10.0  # SVM regularisation
  cue_weight: 8.0  # weight of the identity cues (height, width, clothes) against shape
  across_views: true  # a candidate walking a way the target was not seen walking (toward the sensor, not away) may also pass by a second model, without the cues that change between front and back
  view_min_samples: 5  # ... seen walking that way in at least this many samples
  standing_mps: 0.3  # ... slower than this: standing, facing unknown
  background: true  # train in a background thread
  activation_s: 0.5  # a model trained at sensor time t is used from t + this
following:
  distance_m: 1.5  # keep the target this far ahead ...
  distance_deadband_m: 0.2  # ... give or take this (no forward command inside)
  bearing_deadband_deg: 10.0  # no turn while the target is this close to ahead
  max_forward_bearing_deg: 45.0  # no forward motion while the target is farther off
  k_distance: 1.0  # forward speed per metre of distance error (1/s)
  k_bearing: 2.0  # turn rate per radian of bearing (1/s)
  max_speed_mps: 1.5  # speed limit
  max_reverse_mps: 0.0  # backing away from a target that comes too close, while it is within max_forward_bearing_deg of ahead; the safety corridor behind caps it as the one ahead caps the forward speed (0: never)
  max_turn_radps: 1.2  # turn-rate limit
  max_accel_mps2: 1.5  # acceleration limit
  max_decel_mps2: 1.5  # braking limit (a base may brake harder than it sets off; its own limit still applies)
  max_turn_accel_radps2: 3.0  # turn acceleration limit
  stale_s: 0.3  # zero command when the newest data is older than this
  corridor_length_m: 0.6  # safety stop: no forward motion while non-ground points lie this far ahead (0: none) ...
  corridor_reaction_s: 0.2  # ... and farther ones slow the robot to a speed from which it stops that short of them: what it covers in this time (a sweep and the pipeline's latency) and then braking at max_decel_mps2 ...
  corridor_width_m: 0.7  # ... in a corridor this wide ...
  corridor_curved: false  # ... that bends along the arc from the robot to the target (the path it drives to them; false: straight ahead) ...
  corridor_z_m: [-0.7, 0.9]  # ... between these heights in the sensor frame (m) ...
  corridor_min_points: 5  # ... at least this many (noise is not an obstacle)
  target_clearance_m: 0.5  # points this close to the target are the target
viz:
  color_by: height  # point colours in rerun
  point_radius_m: 0.02  # point size in rerun
