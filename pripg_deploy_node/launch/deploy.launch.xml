<?xml version="1.0"?>
<!-- The deploy graph: the Go2 deploy node with its parameter file (config/deploy.yaml) and a
     policy file; standin:=true adds the simulated Go2 with its pose stream (pripg_sim_node's
     go2_standin) for a rehearsal without the robot. The launch ends when the deploy node does
     (at the goal, or on a safety stop).
     `ros2 launch pripg_deploy_node deploy.launch.xml policy:=policies/p2p_sac_go2_cpu/policy_best.pt standin:=true` -->
<launch>
  <arg name="policy" description="policy file: a pripg-policy-v1 .pt or an exported .onnx"/>
  <arg name="params" default="$(find-pkg-share pripg_learner_node)/config/deploy.yaml"
       description="parameter file of the deploy node"/>
  <arg name="standin" default="false" description="true: also start the simulated Go2 (go2_standin)"/>
  <arg name="standin_backend" default="kinematic" description="the stand-in's model: kinematic or mujoco"/>
  <arg name="standin_params" default="$(find-pkg-share pripg_learner_node)/config/go2_standin.yaml"
       description="parameter file of the stand-in"/>

  <node pkg="pripg_sim_node" exec="go2_standin" name="go2_standin" output="log" if="$(var standin)">
    <param from="$(var standin_params)"/>
    <param name="backend" value="$(var standin_backend)"/>
  </node>
  <node pkg="pripg_deploy_node" exec="go2" name="pripg_go2_deploy" output="screen" on_exit="shutdown">
    <param from="$(var params)"/>
    <param name="policy" value="$(var policy)"/>
  </node>
</launch>
