<?xml version="1.0"?>
<!-- Training on two sim nodes at once (namespaces sim0 and sim1, a planner each): the learner
     steps both as one batch of 2 x num_envs envs.
     `ros2 launch pripg_learner_node train_multi.launch.xml backend:=kinematic config:=smoke` -->
<launch>
  <arg name="backend" default="mujoco" description="simulator backend: mujoco or kinematic"/>
  <arg name="num_envs" default="4" description="envs of each sim node"/>
  <arg name="config" default="cpu" description="training protocol: smoke, cpu, paper, or the path of a protocol file"/>
  <arg name="seed" default="0" description="seed of the run"/>

  <include file="$(find-pkg-share pripg_learner_node)/launch/arena.launch.xml">
    <arg name="backend" value="$(var backend)"/>
    <arg name="num_envs" value="$(var num_envs)"/>
    <arg name="seed" value="0"/>
    <arg name="namespace" value="sim0"/>
  </include>
  <include file="$(find-pkg-share pripg_learner_node)/launch/arena.launch.xml">
    <arg name="backend" value="$(var backend)"/>
    <arg name="num_envs" value="$(var num_envs)"/>
    <arg name="seed" value="1"/>
    <arg name="namespace" value="sim1"/>
  </include>
  <node pkg="pripg_learner_node" exec="train" output="screen" on_exit="shutdown"
        args="--config $(var config) --backend $(var backend) --num-envs $(var num_envs) --seed $(var seed) --sim-namespaces sim0 sim1 --discovery-timeout 60 --no-progress"/>
</launch>
