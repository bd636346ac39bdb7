#!/usr/bin/env python3
"""Writes the MDyn/ABAQUS modal folder `modes/` of the own-bridge example: closed-form sine modes of a
simply supported beam (span L = 40 m), unit-modal-mass normalised, on 21 deck nodes 2 m apart.

    vertical  h_n(x) = sqrt(2/(m L))   sin(n pi x / L),  f_n = (n pi/L)^2 sqrt(EI_v/m) / (2 pi)
    lateral   p_n(x) = sqrt(2/(m L))   sin(n pi x / L),  f_n = (n pi/L)^2 sqrt(EI_l/m) / (2 pi)
    torsion   a_n(x) = sqrt(2/(I_m L)) sin(n pi x / L),  f_n = (n/(2L)) sqrt(GJ/I_m)

with m = 10 000 kg/m, I_m = m r^2 (r = 3 m: 90 000 kg m^2/m) and the stiffnesses derived from round
first frequencies: f_1 = 2.0 Hz vertical (EI_v = 4.150e10 N m^2), 1.2 Hz lateral (EI_l = 1.494e10
N m^2), 3.5 Hz torsion (GJ = 7.056e9 N m^2/rad). Damping 1 % of critical. Five modes, by frequency:
lateral 1 (1.2 Hz), vertical 1 (2.0 Hz), torsion 1 (3.5 Hz), lateral 2 (4.8 Hz), vertical 2 (8.0 Hz,
above the campaign's 5 Hz cap: `wvbi check` reports 4 of 5 kept).

Columns (core/src/modal/mdyn.rs): NodeInformation "label X Y Z"; ModalInformation "U1 U2 U3 UR1 UR2
UR3" per node per mode (lateral p = U2, vertical h = U3, torsion = UR1; UR2 = -dh/dx and UR3 = dp/dx
are written for completeness, wvbi does not read them); FrequencyInformation "f_Hz damping_%";
BeamInformation "element length node1 node2 section"; VehicleBeams "element distance_to_road_m".
Run from this folder: python3 make_modes.py
"""
import math
import os

L, N_EL = 40.0, 20
M, R = 10_000.0, 3.0
I_M = M * R * R
F_V, F_L, F_T = 2.0, 1.2, 3.5  # first vertical, lateral and torsion frequencies, Hz
EI_V = M * (2 * math.pi * F_V / (math.pi / L) ** 2) ** 2
EI_L = M * (2 * math.pi * F_L / (math.pi / L) ** 2) ** 2
GJ = I_M * (2 * L * F_T) ** 2
DAMPING_PCT = 1.0


def f_bending(n, ei):
    return (n * math.pi / L) ** 2 * math.sqrt(ei / M) / (2 * math.pi)


def f_torsion(n):
    return n / (2 * L) * math.sqrt(GJ / I_M)


# (frequency, component, n): component 0 lateral, 1 vertical, 2 torsion.
modes = sorted(
    [
        (f_bending(1, EI_L), 0, 1),
        (f_bending(1, EI_V), 1, 1),
        (f_torsion(1), 2, 1),
        (f_bending(2, EI_L), 0, 2),
        (f_bending(2, EI_V), 1, 2),
    ]
)
xs = [L * i / N_EL for i in range(N_EL + 1)]
os.makedirs("modes", exist_ok=True)
with open("modes/NodeInformation.txt", "w") as f:
    f.write("# label X Y Z (m): the deck axis, x from the west abutment\n")
    for i, x in enumerate(xs):
        f.write(f"{i + 1} {x:.1f} 0.0 0.0\n")
with open("modes/FrequencyInformation.txt", "w") as f:
    f.write("# frequency (Hz), damping (% of critical)\n")
    for fr, _, _ in modes:
        f.write(f"{fr:.6f} {DAMPING_PCT}\n")
with open("modes/ModalInformation.txt", "w") as f:
    f.write("# U1 U2 U3 UR1 UR2 UR3 per node (m, rad), unit modal mass; one block of 21 rows per mode\n")
    for fr, comp, n in modes:
        k = n * math.pi / L
        amp = math.sqrt(2 / ((I_M if comp == 2 else M) * L))
        for x in xs:
            s, c = amp * math.sin(k * x), amp * k * math.cos(k * x)
            u = [0.0] * 6
            if comp == 0:
                u[1], u[5] = s, c
            elif comp == 1:
                u[2], u[4] = s, -c
            else:
                u[3] = s
            f.write(" ".join(f"{v:.9e}" for v in u) + "\n")
with open("modes/BeamInformation.txt", "w") as f:
    f.write("# element, length (m), node 1, node 2, section\n")
    for e in range(N_EL):
        f.write(f"{e + 1} {L / N_EL:.1f} {e + 1} {e + 2} 1\n")
with open("modes/VehicleBeams.txt", "w") as f:
    f.write("# element the vehicle travels on, distance from the shear centre to the road (m)\n")
    for e in range(N_EL):
        f.write(f"{e + 1} 0.5\n")
print(f"EI_v = {EI_V:.4e} N m^2, EI_l = {EI_L:.4e} N m^2, GJ = {GJ:.4e} N m^2/rad")
for fr, comp, n in modes:
    print(f"{['lateral', 'vertical', 'torsion'][comp]} {n}: {fr:.4f} Hz")
