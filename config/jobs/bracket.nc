%
(pmech sample job: a 60 x 40 mm bracket, outline with 5 mm corner radii, two holes, a slot)
(units mm, origin at the lower left corner; config/jobs/bracket.yaml places it)
G21 G90 G17
(two 8 mm holes: pierce on the circle, cut it whole)
G0 X19 Y20
M4 S1000 F6000
G3 I-4 J0
M5
G0 X45 Y20
M4 S1000
G3 I-4 J0
M5
(slot 20 x 6 mm, round ends)
G0 X20 Y32
M4 S1000
G1 X40
G3 X40 Y38 I0 J3
G1 X20
G3 X20 Y32 I0 J-3
M5
(outline, counter-clockwise, 5 mm corner radii)
G0 X5 Y0
M4 S1000
G1 X55
G3 X60 Y5 R5
G1 Y35
G3 X55 Y40 R5
G1 X5
G3 X0 Y35 R5
G1 Y5
G3 X5 Y0 R5
M5
G0 X0 Y0
M30
