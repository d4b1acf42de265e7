image: golden_negated.pgm
origin: [-2.0, 1.0, 0.0]
resolution: 0.5
negate: 1
occupied_thresh: 0.65
free_thresh: 0.196
