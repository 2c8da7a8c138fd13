# particle_filter in simulation (the RSS lab's layout): the simulator publishes /scan and /odom, and the filter
# broadcasts map -> base_link_pf beside the simulator's own base_link. Every parameter is listed in README.md.
particle_filter:
  ros__parameters:
    scan_topic: /scan
    odom_topic: /odom
    map_topic: /map
    particle_filter_frame: base_link_pf
    publish_tf: particle_filter_frame
    num_particles: 200
    num_beams_per_particle: 100
    scan_field_of_view: 4.71
    scan_theta_discretization: 500
    lidar_scale_to_map_scale: 1.0
    lidar_offset_x: 0.275
    body_front: 0.45  # the RSS car's front bumper ahead of base_link (the rear axle), m: walls stop it
    body_rear: 0.13  # its back, behind base_link, m
    deterministic: false
    range_method: lookup
