# Ten aircraft, 2,000 targets (issue 17): the daemon's end-to-end test at scale and, with
# --targets 5000, the stall benchmark (benchmarks/daemon.py --stall).  A 3 x 3 km area
# holds ten groups' loiter circles at the 200 m turn radius; the aircraft come in from the
# west edge 300 m apart, each at its own altitude (100-280 m, 20 m apart: the planner's
# layers between airframe.altitude_min_m and altitude_m).  The SITL's legacy sensor (a
# scan a second with ids: the whole picture from the first seconds) and no evasion keep
# the simulated world light.
name: scale-10
origin: {lat_deg: 55.8721, lon_deg: -4.2882, alt_m: 0.0}
area: {x_m: [0, 3000], y_m: [0, 3000]}
city:
  random: {count: 100, height_m: [5, 50], size_m: [10, 60], street_m: 8, seed: 7}
airframe: {speed_min_m_s: 20, speed_max_m_s: 30, turn_radius_min_m: 200, altitude_m: 300, altitude_min_m: 100}
camera: {fov_deg: 120, range_max_m: 800}
vehicles:
  - {id: 1, sysid: 1, position_m: [0, 150], heading_deg: 90, speed_m_s: 25, alt_m: 100}
  - {id: 2, sysid: 2, position_m: [0, 450], heading_deg: 90, speed_m_s: 25, alt_m: 120}
  - {id: 3, sysid: 3, position_m: [0, 750], heading_deg: 90, speed_m_s: 25, alt_m: 140}
  - {id: 4, sysid: 4, position_m: [0, 1050], heading_deg: 90, speed_m_s: 25, alt_m: 160}
  - {id: 5, sysid: 5, position_m: [0, 1350], heading_deg: 90, speed_m_s: 25, alt_m: 180}
  - {id: 6, sysid: 6, position_m: [0, 1650], heading_deg: 90, speed_m_s: 25, alt_m: 200}
  - {id: 7, sysid: 7, position_m: [0, 1950], heading_deg: 90, speed_m_s: 25, alt_m: 220}
  - {id: 8, sysid: 8, position_m: [0, 2250], heading_deg: 90, speed_m_s: 25, alt_m: 240}
  - {id: 9, sysid: 9, position_m: [0, 2550], heading_deg: 90, speed_m_s: 25, alt_m: 260}
  - {id: 10, sysid: 10, position_m: [0, 2850], heading_deg: 90, speed_m_s: 25, alt_m: 280}
targets: []
targets_random: {count: 2000, seed: 11, speed_max_m_s: 20, margin_m: 0}
sitl:
  gmti: {model: legacy}
  targets: {evasion: none}
planner:
  groups: 10
  regroup_period_s: 60
  seed: 1
