%
(pmech sample job: the letters "PM", 20 mm high, single-line strokes: sharp corners)
(blended within job.path_tolerance_m, the bowl of the P an arc; config/jobs/bracket.yaml)
(places it)
G21 G90 G17
(P: the stem, then the bowl)
G0 X2 Y2
M4 S700 F4800
G1 Y22
G1 X8
G2 X8 Y12 I0 J-5
G1 X2
M5
(M)
G0 X18 Y2
M4 S700
G1 Y22
G1 X25 Y10
G1 X32 Y22
G1 Y2
M5
G0 X0 Y0
M30
