"""Mathematics of the closed loop: no ROS, no files, no clocks (the design brief, section 2)."""
