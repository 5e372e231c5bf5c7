%
(pmech sample job: an 80 mm circle that crosses the out-out type-II position twice)
(the locus of lined-up distal links passes y = 0.490 m on the centre line; on a curve the)
(path needs force across the distal links there, which only the auxiliary drives can give)
G21 G90 G17
G0 X0 Y40
M4 S1000 F3000
G3 I0 J-40
M5
G0 X0 Y0
M30
