<?xml version="1.0"?>
<!-- The training graph that `ros2 run pripg_learner_node train` starts by itself: the sim node,
     the REAP planner and the learner, which finds the two running and trains on them. The launch
     ends when the learner does (Ctrl-C: the learner saves its checkpoint, then all stop).
     `ros2 launch pripg_learner_node train.launch.xml backend:=kinematic config:=smoke`
     The protocol file (config:=) holds everything else of the run, run_dir included. -->
<launch>
  <arg name="backend" default="mujoco" description="simulator backend: mujoco or kinematic"/>
  <arg name="num_envs" default="8" description="envs of the sim node"/>
  <arg name="config" default="cpu" description="training protocol: smoke, cpu, paper, or the path of a protocol file"/>
  <arg name="seed" default="0" description="seed of the run and of the sim node's envs"/>

  <include file="$(find-pkg-share pripg_learner_node)/launch/arena.launch.xml">
    <arg name="backend" value="$(var backend)"/>
    <arg name="num_envs" value="$(var num_envs)"/>
    <arg name="seed" value="$(var seed)"/>
  </include>
  <node pkg="pripg_learner_node" exec="train" output="screen" on_exit="shutdown"
        args="--config $(var config) --backend $(var backend) --num-envs $(var num_envs) --seed $(var seed) --discovery-timeout 60 --no-progress"/>
</launch>
