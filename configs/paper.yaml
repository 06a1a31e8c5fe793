body:
  kind: upper17
  edge_spacing_px: 1.0
  min_distance_mm: 1500.0
  fk: fused
