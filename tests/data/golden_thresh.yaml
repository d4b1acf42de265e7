image: golden.pgm
origin: [-2.0, 1.0, 0.0]
mode: scale
resolution: 0.5
negate: 0
occupied_thresh: 0.65
free_thresh: 0.2
