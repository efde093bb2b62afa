-- What the upload's check found about a mold, for the engineer who uploaded it: its bounding box
-- (m, after the unit conversion: a mold in mm uploaded as m reads 1000x too large here), its
-- surface area (m²) and how many triangles were wound against their neighbours and turned
-- (the planner uses the turned mesh). Molds stored before this migration get NULL here and are
-- filled in by `layup serve` at its next start (the stored bytes are read again).
ALTER TABLE molds ADD COLUMN bounds_min_x REAL;
ALTER TABLE molds ADD COLUMN bounds_min_y REAL;
ALTER TABLE molds ADD COLUMN bounds_min_z REAL;
ALTER TABLE molds ADD COLUMN bounds_max_x REAL;
ALTER TABLE molds ADD COLUMN bounds_max_y REAL;
ALTER TABLE molds ADD COLUMN bounds_max_z REAL;
ALTER TABLE molds ADD COLUMN area_m2 REAL;
ALTER TABLE molds ADD COLUMN reoriented_triangles INTEGER;
