# Outdoors, on open ground with sparse structure (a campus, a park): use with `lopf run --config
# configs/outdoor.yaml`, `lopf live --config ...` or `lopf eval configs/outdoor.yaml`. Any key left out keeps
# its default (`lopf dump-config`).
#
# KISS-ICP registers only what the detector does not call ground (the default too, since the README's "The
# ground and what lies past it"), without deskewing, and its map keeps 5 points a voxel instead of 20. On the
# simulated suite (seeds 2000-2001, with the ground kept by default then and registered to 60 m) the first two
# took campus-follow's TT from 0.676 to 0.914 and vibration's from 0.652 to 0.765, with half the failed
# registrations; the third halves a registration's cost outdoors (README, "Ego-motion outdoors"). The last two
# are not the default: the closed-loop demo's seeds moved to swaps with deskewing off. Against the later defaults
# (ground left out, registered to 30 m; seeds 3000-3001) it keeps TT and halves the registration's cost
# (campus-follow 25 / 18 -> 10 / 7 ms p50); the target's world error moves both ways (1.15 / 1.30 -> 0.39 / 3.43 m).
odometry:
  mode: kiss_icp
  ground: drop
  deskew: false
  max_points_per_voxel: 5
