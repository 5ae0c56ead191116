# A room that is not the paper's (tests/test_own_room.py, docs/own-room.md): other walls, four
# cylinders of three radii elsewhere, another goal, a spawn band at the bottom.
walls: {x_min: -1.0, x_max: 3.0, y_min: -1.5, y_max: 2.5}
cylinders:
  - {x: 2.2, y: 0.3, radius: 0.25}
  - {x: -0.2, y: 1.3, radius: 0.2}
  - {x: 2.3, y: 1.7, radius: 0.3}
  - {x: 0.2, y: -0.9, radius: 0.2}
goal: {x: 1.0, y: 1.9, radius: 0.3}
spawn: {y_max: -0.3, clearance: 0.15, yaw_deg: 90.0}
robot: {radius: 0.32}
