# The light vehicle with its c.g. at the mrc: a documented departure from the data (nearly neutral in pitch).
preset: light_cg_at_mrc
aero_corrections: true
