# ros2_control controllers for a 2-DOF (hip, knee) exoskeleton driven by exo_controller with
# command_interface: forward_effort (docs/ros2_control.md). Load with the controller
# manager (ros2_control_node ... --ros-args --params-file controllers.yaml), then spawn both:
#   ros2 run controller_manager spawner joint_state_broadcaster effort_controller
# The robot's hardware interface must export, per joint, an effort command interface and
# position, velocity and effort state interfaces (the <ros2_control> tag of its URDF).
controller_manager:
  ros__parameters:
    update_rate: 1000           # Hz: exo_controller's dt of 1 ms

    joint_state_broadcaster:
      type: joint_state_broadcaster/JointStateBroadcaster

    effort_controller:
      type: effort_controllers/JointGroupEffortController

joint_state_broadcaster:
  ros__parameters:
    # /joint_states with these joints, in this order (exo_controller matches them by name)
    joints:
      - hip
      - knee
    interfaces:
      - position
      - velocity
      - effort

effort_controller:
  ros__parameters:
    # ~/commands = /effort_controller/commands: std_msgs/Float64MultiArray, data in this
    # order, N m (exo_controller's forward_effort.topic default)
    joints:
      - hip
      - knee
