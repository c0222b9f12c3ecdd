# The light vehicle with its c.g. at the mrc: a documented departure from the data.
preset: light_cg_at_mrc
