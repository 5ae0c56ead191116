<?xml version="1.0"?>
<!-- One arena of the training graph: a sim node and its REAP planner, in a namespace.
     `ros2 launch pripg_learner_node arena.launch.xml backend:=kinematic namespace:=sim0` -->
<launch>
  <arg name="backend" default="mujoco" description="simulator backend: mujoco or kinematic"/>
  <arg name="num_envs" default="8" description="envs of the sim node"/>
  <arg name="seed" default="0" description="seed of the sim node's envs"/>
  <arg name="namespace" default="" description="namespace of the sim and planner nodes ('' is the root)"/>
  <arg name="sim_params" default="$(find-pkg-share pripg_learner_node)/config/sim.yaml"
       description="parameter file of the sim node"/>
  <arg name="reap_params" default="$(find-pkg-share pripg_learner_node)/config/reap.yaml"
       description="parameter file of the planner node"/>

  <node pkg="pripg_sim_node" exec="sim" name="pripg_sim" namespace="$(var namespace)" output="log">
    <param from="$(var sim_params)"/>
    <param name="backend" value="$(var backend)"/>
    <param name="num_envs" value="$(var num_envs)"/>
    <param name="seed" value="$(var seed)"/>
  </node>
  <node pkg="pripg_planner_node" exec="reap" name="pripg_reap" namespace="$(var namespace)" output="log">
    <param from="$(var reap_params)"/>
  </node>
</launch>
