#!/usr/bin/env python3
"""Builds the project's 55-artery data from the reference copy beside the repository.

Reads  ../../../../shared/data/cardiovascular/arteries_55.csv  (TL55 / Shahrbabak 2026
Table S1, see README.md) and writes, next to this script:

  arteries_55.csv  - the tree with the inconsistencies listed in README.md fixed
  geometry_55.csv  - 3D start/end/centre of every artery, chamber and pulmonary centres

Deterministic; no third-party modules. Re-run after editing DIRECTIONS or FIXES and
commit both outputs (host tests check them for consistency).
"""
import csv
import math
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
SRC = os.path.join(HERE, "../../../../shared/data/cardiovascular/arteries_55.csv")

# ---- fixes to the source table (README.md, "Fixes") --------------------------------
# Right tibial lengths are swapped relative to the left side and to the classic table
# (anterior tibial 34.4 cm x 0.9 = 30.96, posterior 32.2 x 0.9 = 28.98).
FIXES = {
    41: {"length_cm": "28.98"},   # R. post. tibial (was 30.96)
    42: {"length_cm": "30.96"},   # R. ant. tibial (was 28.98)
    44: {"angle_deg_from_head_axis": "180"},  # R. ulnar II points to the hand (was 0)
    45: {"angle_deg_from_head_axis": "180"},  # L. ulnar II (was 0)
    30: {"angle_deg_from_head_axis": "-90"},  # L. renal goes to the subject's left (was +90)
}

# ---- geometry -----------------------------------------------------------------------
# Frame: origin at the aortic valve; x = subject's LEFT, y = ANTERIOR, z = CRANIAL (cm).
# Each artery starts where its parent ends and runs along the unit vector of `dir` for a
# chord of length/tortuosity (tortuosity >= 1: curved or winding vessels are longer than
# the straight line between their ends). Right-side vessels mirror the left in x.
# Rationale per row; adult supine anatomy, arms at the sides, palms forward.
DIRECTIONS = {
    1: ((-0.35, 0.35, 0.87), 1.50, "ascending aorta: up, right and forward from the valve; curved root"),
    2: ((0.45, -0.60, 0.66), 1.15, "arch I: turns back and left over the right pulmonary artery"),
    3: ((-0.45, -0.15, 0.88), 1.05, "brachiocephalic trunk: up and right behind the manubrium"),
    4: ((-0.90, -0.15, 0.40), 1.00, "right subclavian I: out to the right over the pleura"),
    5: ((0.05, -0.10, 1.00), 1.00, "right common carotid: up the neck"),
    6: ((0.15, -0.30, 0.94), 1.10, "right vertebral: up and back into the transverse foramina"),
    7: ((-0.38, -0.10, -0.92), 1.10, "right subclavian II/axillary/brachial: over the first rib and down the arm to the elbow"),
    8: ((-0.10, 0.10, -0.99), 1.02, "right radial: down the lateral forearm to the wrist"),
    9: ((0.10, 0.05, -0.99), 1.02, "right ulnar I: down the medial forearm"),
    10: ((0.40, -0.80, -0.45), 1.15, "arch II: back and left to the spine, starting down"),
    11: ((0.10, -0.05, 0.99), 1.00, "left common carotid: up the neck"),
    12: ((-0.05, 0.05, -1.00), 1.10, "thoracic aorta I: down left of the spine"),
    13: ((-0.05, 0.05, -1.00), 1.10, "thoracic aorta II: down to the aortic hiatus"),
    14: ((0.30, -0.90, -0.30), 1.00, "intercostals (lumped): back and sideways along the ribs"),
    15: ((0.80, -0.20, 0.55), 1.00, "left subclavian I: up and out to the left"),
    16: ((-0.15, -0.30, 0.94), 1.10, "left vertebral: up and back"),
    17: ((0.38, -0.10, -0.92), 1.10, "left subclavian II/axillary/brachial: down the left arm"),
    18: ((-0.10, 0.05, -0.99), 1.02, "left ulnar I: down the medial forearm"),
    19: ((0.10, 0.10, -0.99), 1.02, "left radial: down the lateral forearm"),
    20: ((0.00, 0.90, -0.40), 1.00, "celiac trunk I: forward from the aorta at T12"),
    21: ((0.00, 0.90, -0.40), 1.00, "celiac trunk II: forward"),
    22: ((-0.85, 0.30, 0.30), 1.10, "hepatic: right, forward and up to the liver"),
    23: ((0.90, -0.30, 0.10), 1.20, "splenic: left and back to the spleen, tortuous"),
    24: ((0.40, 0.60, 0.70), 1.10, "left gastric: up and left to the cardia"),
    25: ((0.00, 0.05, -1.00), 1.05, "abdominal aorta I"),
    26: ((0.00, 0.60, -0.80), 1.00, "superior mesenteric: forward and down into the mesentery"),
    27: ((0.00, 0.05, -1.00), 1.05, "abdominal aorta II"),
    28: ((-0.90, -0.30, -0.20), 1.00, "right renal: to the right kidney, slightly back and down"),
    29: ((0.00, 0.05, -1.00), 1.05, "abdominal aorta III"),
    30: ((0.90, -0.30, -0.20), 1.00, "left renal: to the left kidney"),
    31: ((0.00, 0.05, -1.00), 1.05, "abdominal aorta IV"),
    32: ((0.40, 0.50, -0.77), 1.00, "inferior mesenteric: forward, left and down"),
    33: ((0.00, 0.05, -1.00), 1.05, "abdominal aorta V: to the bifurcation at L4"),
    34: ((-0.42, 0.00, -0.91), 1.00, "right common iliac: down and out"),
    35: ((-0.30, 0.35, -0.89), 1.00, "right external iliac: down, out and forward to the groin"),
    36: ((-0.20, -0.60, -0.77), 1.00, "right internal iliac: down and back into the pelvis"),
    37: ((-0.15, -0.25, -0.95), 1.00, "right deep femoral: down the back of the thigh"),
    38: ((0.08, -0.10, -0.99), 1.00, "right femoral/popliteal: down the thigh, inward and back to the knee"),
    39: ((-0.10, 0.35, 0.93), 1.05, "right external carotid: up and forward to the face"),
    40: ((0.10, -0.20, 0.97), 1.10, "left internal carotid: up and back to the skull base"),
    41: ((0.05, -0.15, -0.99), 1.00, "right posterior tibial: down the back of the leg to the medial ankle"),
    42: ((-0.10, 0.20, -0.97), 1.00, "right anterior tibial: down the front of the leg"),
    43: ((0.00, -0.20, -0.98), 1.00, "right interosseous: deep in the forearm"),
    44: ((0.05, 0.10, -0.99), 1.02, "right ulnar II: on to the wrist (PPG site)"),
    45: ((-0.05, 0.10, -0.99), 1.02, "left ulnar II: on to the wrist"),
    46: ((0.00, -0.20, -0.98), 1.00, "left interosseous: deep in the forearm"),
    47: ((-0.10, -0.20, 0.97), 1.10, "right internal carotid: up and back"),
    48: ((0.10, 0.35, 0.93), 1.05, "left external carotid: up and forward"),
    49: ((0.42, 0.00, -0.91), 1.00, "left common iliac"),
    50: ((0.30, 0.35, -0.89), 1.00, "left external iliac"),
    51: ((0.20, -0.60, -0.77), 1.00, "left internal iliac"),
    52: ((0.15, -0.25, -0.95), 1.00, "left deep femoral"),
    53: ((-0.08, -0.10, -0.99), 1.00, "left femoral/popliteal"),
    54: ((-0.05, -0.15, -0.99), 1.00, "left posterior tibial"),
    55: ((0.10, 0.20, -0.97), 1.00, "left anterior tibial"),
}

# Centres of the heart chambers and pulmonary compartments (same frame). The long axis
# of the heart runs from the base (right, back, up) to the apex (5th intercostal space,
# mid-clavicular line, ~ (8, 4, -8)); the aortic valve sits at the base.
COMPARTMENTS = [
    ("lv", "left ventricle", (4.0, 2.0, -4.0), "midway from the aortic valve to the apex"),
    ("rv", "right ventricle", (1.0, 5.0, -5.0), "anterior, right of the LV, behind the sternum"),
    ("la", "left atrium", (1.5, -3.5, -1.0), "posterior, at the base, in front of the oesophagus"),
    ("ra", "right atrium", (-3.5, -1.0, -2.0), "right heart border, at the base"),
    ("pa", "pulmonary arteries", (1.0, 1.0, 3.0), "pulmonary trunk and the proximal branches, left of the ascending aorta"),
    ("pv", "pulmonary veins and capillaries", (1.0, -4.0, 0.0), "between the hila and the left atrium"),
]


def read_source():
    with open(SRC, newline="") as f:
        comments, rows = [], []
        lines = f.read().splitlines()
    header = None
    for line in lines:
        if line.startswith("#"):
            comments.append(line)
            continue
        if header is None:
            header = next(csv.reader([line]))
            continue
        rows.append(dict(zip(header, next(csv.reader([line])))))
    return comments, header, rows


def main():
    comments, header, rows = read_source()
    for r in rows:
        fix = FIXES.get(int(r["index"]))
        if fix:
            r.update(fix)
    with open(os.path.join(HERE, "arteries_55.csv"), "w", newline="") as f:
        f.write("# cardiotwin copy of ../shared/data/cardiovascular/arteries_55.csv with the fixes of README.md applied (written by make_network55.py).\n")
        for c in comments:
            f.write(c + "\n")
        w = csv.DictWriter(f, fieldnames=header, lineterminator="\n")
        w.writeheader()
        w.writerows(rows)

    by_index = {int(r["index"]): r for r in rows}
    end = {}
    out = []
    # Parents before children (R. renal, 28, hangs off abdominal aorta III, 29).
    order, queue = [], [i for i, r in by_index.items() if not r["parent"]]
    while queue:
        i = queue.pop(0)
        order.append(i)
        queue += [int(c) for c in by_index[i]["children"].split()]
    if sorted(order) != sorted(by_index):
        sys.exit("arteries_55.csv is not one tree rooted at the ascending aorta")
    for i in order:
        r = by_index[i]
        parent = int(r["parent"]) if r["parent"] else None
        start = (0.0, 0.0, 0.0) if parent is None else end[parent]
        d, tort, why = DIRECTIONS[i]
        n = math.sqrt(sum(c * c for c in d))
        chord = float(r["length_cm"]) / tort
        stop = tuple(s + chord * c / n for s, c in zip(start, d))
        end[i] = stop
        mid = tuple(0.5 * (a + b) for a, b in zip(start, stop))
        out.append(("artery", i, r["name"], start, stop, mid, tort, why))
    with open(os.path.join(HERE, "geometry_55.csv"), "w", newline="") as f:
        f.write("# cardiotwin 3D geometry of the 55-artery tree (written by make_network55.py; assumptions in README.md).\n")
        f.write("# Frame: origin aortic valve; x subject LEFT, y ANTERIOR, z CRANIAL; cm. Centre = chord midpoint (uniform tube).\n")
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["kind", "index", "name", "x0_cm", "y0_cm", "z0_cm", "x1_cm", "y1_cm", "z1_cm",
                    "xc_cm", "yc_cm", "zc_cm", "tortuosity", "rationale"])
        for kind, i, name, s, e, m, tort, why in sorted(out, key=lambda o: o[1]):
            w.writerow([kind, i, name] + [f"{v:.3f}" for v in s + e + m] + [f"{tort:.2f}", why])
        for k, (key, name, c, why) in enumerate(COMPARTMENTS):
            w.writerow(["compartment", key, name] + [""] * 6 + [f"{v:.3f}" for v in c] + ["", why])
    # Landmarks, for the README.
    for label, i in [("carotid bifurcation (R)", 5), ("elbow (R)", 7), ("wrist, ulnar (R)", 44),
                     ("aortic bifurcation", 33), ("groin (R)", 35), ("knee (R)", 38), ("ankle (R, post. tibial)", 41)]:
        print(f"{label:26s} x {end[i][0]:7.1f} y {end[i][1]:6.1f} z {end[i][2]:7.1f}")


if __name__ == "__main__":
    sys.exit(main())
