"""A 2D racecar simulator on pymunk: world from an occupancy map, car dynamics, VESC odometry and Hokuyo lidar."""
