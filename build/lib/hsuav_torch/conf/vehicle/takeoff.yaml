# Take-off gross weight 136,078 kg, c.g. 2.85 m aft of the mrc (hsuav_torch/vehicle/presets.py).
preset: takeoff
aero_corrections: true
