<?xml version="1.0"?>
<!-- Record the training graph's topics (the root namespace's sim and planner, and the learner's
     metrics) to a rosbag2 MCAP bag, as the record flag of train does; Ctrl-C closes the bag.
     `ros2 launch pripg_bag record.launch.xml bag:=runs/bag1` -->
<launch>
  <arg name="bag" description="bag directory to create (must not exist)"/>
  <node pkg="pripg_bag" exec="record" name="pripg_recorder" output="screen"
        args="$(var bag) --topics /pripg/observation /pripg/action /pripg/privileged/state /pripg/privileged/arena /pripg/metrics /pripg/viz /pripg/viz/plan"/>
</launch>
