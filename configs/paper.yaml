# The paper's section 4 scenario (Kim & Crassidis, FUSION 2010): a 500 x 700 m
# operational area, 3 UAVs near x = 0 m, y = 200 m at 100 m, a random city of
# 40 buildings 10-60 m across and 5-50 m high, a 120 degree camera with 800 m
# range, and about 200 targets inside the area.
name: paper-demo
origin: {lat_deg: 55.8721, lon_deg: -4.2882, alt_m: 0.0}   # Glasgow; local ENU metres about it
area: {x_m: [0, 500], y_m: [0, 700]}
city:
  buildings: []
  geojson: null
  mesh: null
  random: {count: 40, height_m: [5, 50], size_m: [10, 60], street_m: 8, seed: 7}
airframe: {speed_min_m_s: 20, speed_max_m_s: 30, turn_radius_min_m: 200, altitude_m: 100}
camera: {fov_deg: 120, range_max_m: 800}
vehicles:
  - {id: 1, sysid: 1, position_m: [0, 180], heading_deg: 90, speed_m_s: 25}
  - {id: 2, sysid: 2, position_m: [0, 200], heading_deg: 90, speed_m_s: 25}
  - {id: 3, sysid: 3, position_m: [0, 220], heading_deg: 90, speed_m_s: 25}
targets: []
targets_random: {count: 200, seed: 11, speed_max_m_s: 20, margin_m: 0}
# the tracker matched to the SITL radar's clutter (sitl.gmti.false_alarms_per_km2: 1)
tracks: {tracker: {clutter_per_km2: 1}}
planner:
  groups: 3
  regroup_period_s: 60
  seed: 1
  grouping: {refine: true}
