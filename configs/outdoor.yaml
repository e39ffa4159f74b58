# Outdoors, on open ground with sparse structure (a campus, a park): use with `lopf run --config
# configs/outdoor.yaml`, `lopf live --config ...` or `lopf eval configs/outdoor.yaml`. Any key left out keeps
# its default (`lopf dump-config`).
#
# KISS-ICP registers only what the detector does not call ground, and without deskewing. On the simulated
# suite (seeds 2000-2001) this took campus-follow's TT from 0.676 to 0.914 and vibration's from 0.652 to 0.765,
# with half the failed registrations (README, "Ego-motion outdoors"). Indoors the default does as well or
# better, and the closed-loop demo's seeds move to swaps with either change, so it is not the default.
odometry:
  mode: kiss_icp
  ground: drop
  deskew: false
