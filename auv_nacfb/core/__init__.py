"""Mathematics of the closed loop: no ROS, no files, no clocks (DESIGN.md section 2)."""
