# use_sim_time per node, for a component_container (launch/paper_spiral.launch.yaml,
# composed:=true): its ROS arguments (-p) reach every node of the process, but plant_sim owns
# time (it publishes /clock) and keeps the system clock, so the three nodes that follow
# /clock get it here, by name, in any namespace.
/**/path_guidance:
  ros__parameters:
    use_sim_time: true
/**/nacfb_controller:
  ros__parameters:
    use_sim_time: true
/**/disturbance_generator:
  ros__parameters:
    use_sim_time: true
