"""The paper's published numbers, in one place: Tables I and II, the numbers its text gives, and the
reference marks of the sweeps' figures, computed from the tables."""

from __future__ import annotations

from statistics import fmean

from ohpl.proxy.task import START_ROWS, START_STEPS, STARTS

MIDDLE_TOP = START_ROWS["middle"] + START_ROWS["top"]
BOTTOM = START_ROWS["bottom"]

# Table I: success % (SE %) per start (in STARTS' order), static objects.
_TABLE1_ROWS = {
    ("Scratch", "base"): [(100.0, 0.0), (100.0, 0.0), (87.5, 6.8), (100.0, 0.0), (91.7, 5.6), (100.0, 0.0),
                          (100.0, 0.0), (100.0, 0.0), (95.8, 4.1)],
    ("Scratch", "full"): [(100.0, 0.0), (100.0, 0.0), (100.0, 0.0), (100.0, 0.0), (100.0, 0.0), (87.5, 6.8),
                          (87.5, 6.8), (100.0, 0.0), (87.5, 6.8)],
    ("OHPL", "base"): [(95.8, 4.1), (95.8, 4.1), (75.0, 8.8), (91.7, 5.6), (95.8, 4.1), (70.8, 9.3),
                       (20.8, 8.3), (8.3, 5.6), (4.2, 4.1)],
    ("OHPL", "full"): [(95.8, 4.1), (79.2, 8.3), (79.2, 8.3), (79.2, 8.3), (87.5, 6.8), (83.3, 7.6),
                       (37.5, 9.9), (54.2, 10.2), (4.2, 4.1)],
}
PAPER_TABLE1 = {m: dict(zip(STARTS, v)) for m, v in _TABLE1_ROWS.items()}

# Table II: success % (SE %) per object, moving objects (keys: ohpl.robot.objects.PAPER_OBJECTS).
TABLE2_OBJECTS = ("baseball", "cup-H", "cup-J", "rubiks", "apple", "mug", "can", "cracker")
_TABLE2_ROWS = {
    ("Scratch", "base"): [(28.4, 5.0), (87.7, 3.7), (77.8, 4.6), (92.6, 2.9), (58.0, 5.5), (64.2, 5.3),
                          (85.2, 3.9), (63.0, 5.4)],
    ("Scratch", "full"): [(29.6, 5.1), (75.3, 4.8), (58.0, 5.5), (42.0, 5.5), (71.6, 5.0), (55.6, 5.5),
                          (84.0, 4.1), (98.8, 1.2)],
    ("OHPL", "base"): [(67.9, 5.2), (82.7, 4.2), (54.3, 5.5), (90.1, 3.3), (69.1, 5.1), (66.7, 5.2),
                       (56.8, 5.5), (66.7, 5.2)],
    ("OHPL", "full"): [(79.0, 4.5), (66.7, 5.2), (84.0, 4.1), (75.3, 4.8), (92.6, 2.9), (91.4, 3.1),
                       (90.1, 3.3), (76.5, 4.7)],
}
PAPER_TABLE2 = {m: dict(zip(TABLE2_OBJECTS, v)) for m, v in _TABLE2_ROWS.items()}

PAPER_SHARE = 0.01  # %: the dynamic filter's share of the full network's parameters (Sec. IV-B and V)
PAPER_STEPS = tuple(map(float, START_STEPS))  # steps to localise the object (Sec. III-D and IV-A)

# The range of OHPL-full's success from the bottom starts B, BL, BR (Table I).
PAPER_BOTTOM = (min(PAPER_TABLE1["OHPL", "full"][s][0] for s in BOTTOM),
                max(PAPER_TABLE1["OHPL", "full"][s][0] for s in BOTTOM))
# Scratch's success on moving objects: the mean over Table II's objects of its base and full cells.
PAPER_SCRATCH_MOVING = fmean(PAPER_TABLE2[m][o][0] for m in (("Scratch", "base"), ("Scratch", "full"))
                             for o in TABLE2_OBJECTS)
