# A larger fleet over a larger city, for issue 17's scale figures (benchmarks/scale.py):
# ten aircraft over a 1.5 x 1.5 km area with 250 random buildings (about the paper's
# density of buildings), thousands of targets. The altitude envelope 80-260 m holds ten
# layers 20 m apart, one per aircraft, all clear of the 50 m buildings by the 30 m
# clearance; the aircraft start on them, 160 m apart along the west edge.
name: scale-10
origin: {lat_deg: 55.8721, lon_deg: -4.2882, alt_m: 0.0}
area: {x_m: [0, 1500], y_m: [0, 1500]}
city:
  buildings: []
  geojson: null
  mesh: null
  random: {count: 250, height_m: [5, 50], size_m: [10, 60], street_m: 8, seed: 7}
airframe: {speed_min_m_s: 20, speed_max_m_s: 30, turn_radius_min_m: 200, altitude_m: 260, altitude_min_m: 80}
camera: {fov_deg: 120, range_max_m: 800}
vehicles:
  - {id: 1, sysid: 1, position_m: [0, 40], heading_deg: 90, speed_m_s: 25, alt_m: 260}
  - {id: 2, sysid: 2, position_m: [0, 200], heading_deg: 90, speed_m_s: 25, alt_m: 240}
  - {id: 3, sysid: 3, position_m: [0, 360], heading_deg: 90, speed_m_s: 25, alt_m: 220}
  - {id: 4, sysid: 4, position_m: [0, 520], heading_deg: 90, speed_m_s: 25, alt_m: 200}
  - {id: 5, sysid: 5, position_m: [0, 680], heading_deg: 90, speed_m_s: 25, alt_m: 180}
  - {id: 6, sysid: 6, position_m: [0, 840], heading_deg: 90, speed_m_s: 25, alt_m: 160}
  - {id: 7, sysid: 7, position_m: [0, 1000], heading_deg: 90, speed_m_s: 25, alt_m: 140}
  - {id: 8, sysid: 8, position_m: [0, 1160], heading_deg: 90, speed_m_s: 25, alt_m: 120}
  - {id: 9, sysid: 9, position_m: [0, 1320], heading_deg: 90, speed_m_s: 25, alt_m: 100}
  - {id: 10, sysid: 10, position_m: [0, 1480], heading_deg: 90, speed_m_s: 25, alt_m: 80}
targets: []
targets_random: {count: 5000, seed: 11, speed_max_m_s: 20, margin_m: 0}
tracks: {tracker: {clutter_per_km2: 1}}
planner:
  groups: 10
  regroup_period_s: 60
  seed: 1
  grouping: {refine: true}
