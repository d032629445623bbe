# A small hand-drawn block with explicit buildings and targets: a starting
# point for your own scenario.  Footprints are local ENU metres about origin.
name: downtown-block
origin: {lat_deg: 55.8721, lon_deg: -4.2882, alt_m: 0.0}
area: {x_m: [0, 500], y_m: [0, 700]}
city:
  buildings:
    - {footprint_m: [[50, 60], [90, 60], [90, 120], [50, 120]], height_m: 35}
    - {footprint_m: [[150, 300], [210, 300], [210, 340], [150, 340]], height_m: 48}
    - {footprint_m: [[300, 420], [340, 420], [340, 500], [300, 500]], height_m: 22}
    - {footprint_m: [[380, 120], [450, 120], [450, 170], [380, 170]], height_m: 15}
    - {footprint_m: [[240, 560], [300, 560], [270, 620]], height_m: 30}
airframe: {speed_min_m_s: 20, speed_max_m_s: 30, turn_radius_min_m: 200, altitude_m: 100}
camera: {fov_deg: 120, range_max_m: 800}
vehicles:
  - {id: 1, sysid: 1, position_m: [0, 200], heading_deg: 0, speed_m_s: 25}
  - {id: 2, sysid: 2, position_m: [500, 500], heading_deg: 270, speed_m_s: 22}
targets:
  - {id: 17, position_m: [120, 340], velocity_m_s: [3, -1]}
  - {id: 18, position_m: [130, 360], velocity_m_s: [0, 2]}
  - {id: 19, position_m: [110, 300], velocity_m_s: [-1, 0]}
  - {id: 20, position_m: [100, 380], velocity_m_s: [2, 2]}
  - {id: 21, position_m: [140, 320]}
  - {id: 42, position_m: [400, 600], velocity_m_s: [-2, 0]}
  - {id: 43, position_m: [420, 620]}
  - {id: 44, position_m: [380, 640], velocity_m_s: [1, -1]}
  - {id: 45, position_m: [410, 580]}
  - {id: 46, position_m: [440, 650], velocity_m_s: [0, -3]}
  - {id: 99, position_m: [650, 100]}       # outside the area: listed, not grouped
planner:
  groups: 2
  regroup_period_s: 60
