# Light end of the TM-102610 mass model: 63,500 kg, c.g. 4.467 m aft of the mrc (hsuav_torch/vehicle/presets.py).
preset: light
aero_corrections: true
