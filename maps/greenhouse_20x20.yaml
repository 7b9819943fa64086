# The outer walls of a 20 m x 20 m greenhouse bay, as nav2's map_server loads it.
image: greenhouse_20x20.pgm
mode: trinary
resolution: 0.05
origin: [-10.0, -10.0, 0.0]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.25
