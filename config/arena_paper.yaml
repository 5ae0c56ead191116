# The paper's arena (Section VI-B), the default of every command: `--arena FILE` gives another
# room to train, evaluate, the sim, the planner, the Go2 stand-in and `go2` (docs/own-room.md).
# World frame, metres: x to the right, y towards the goal; the floor plane of the calibrated
# mocap frame. Read by pripg_core.arena.load_arena, which checks it: the goal and the spawn
# region inside the walls, no two cylinders overlapping, a spawn region with room for a robot.
walls: {x_min: -2.2, x_max: 2.0, y_min: -2.0, y_max: 3.5}
# cylinder centres and radii (m)
cylinders:
  - {x: 0.0, y: 0.15, radius: 0.23}    # entry
  - {x: 0.0, y: 1.45, radius: 0.23}    # centre
  - {x: 1.3, y: 0.75, radius: 0.23}
  - {x: -1.3, y: 0.75, radius: 0.23}
  - {x: 1.3, y: -0.45, radius: 0.23}
  - {x: -1.3, y: -0.45, radius: 0.23}
# success: the robot centre within `radius` of the goal
goal: {x: 0.0, y: 2.8, radius: 0.3}
# spawns are drawn uniformly over the rectangle x_min..x_max, y_min..y_max (keys left out: the
# walls), `clearance` m beyond the collision distance from every cylinder and wall, facing yaw_deg
# (90: +y, towards the goal)
spawn: {y_max: 0.0, clearance: 0.15, yaw_deg: 90.0}
# the disc that stands for the Go2's footprint in the collision test (kinematic backend, planner)
robot: {radius: 0.32}
