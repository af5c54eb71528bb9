# Nav2 (Jazzy) local costmap fed by farsight's ROS 2 node, for a vehicle `ugv1`.
# Merge these keys into your nav2_params.yaml (`local_costmap:` section). docs/ROS2.md
# walks through it; tests/tests/e2e_ros2.rs parses this file and runs a port of Nav2's
# ObstacleLayer filters and StaticLayer value rule with these values.
local_costmap:
  local_costmap:
    ros__parameters:
      global_frame: odom
      robot_base_frame: base_link
      rolling_window: true
      # Metres: farsight's grid reaches 40 m ahead and 20 m to each side
      # (costmap_range_m, costmap_half_width_m), so 90 m x 90 m around the robot.
      width: 90
      height: 90
      resolution: 0.2          # farsight's grid resolution (costmap_resolution_m)
      update_frequency: 5.0
      publish_frequency: 2.0
      transform_tolerance: 0.5
      # How the static layer reads farsight's 0-100 grid: >= 50 is an obstacle
      # (lethal), 0-49 a scaled traversal cost, -1 unknown stays unknown.
      # With `ros2_trinary_costmap = true` on farsight, Nav2's defaults
      # (lethal_cost_threshold 100, trinary_costmap true) read the 0/100/-1 grid as meant.
      lethal_cost_threshold: 50
      trinary_costmap: false
      track_unknown_space: true
      plugins: ["farsight_grid", "farsight_obstacles", "inflation_layer"]
      farsight_grid:
        plugin: "nav2_costmap_2d::StaticLayer"
        map_topic: /ugv1/farsight/costmap
        map_subscribe_transient_local: true
        subscribe_to_updates: false
        transform_tolerance: 0.5
      farsight_obstacles:
        plugin: "nav2_costmap_2d::ObstacleLayer"
        enabled: true
        # Layer-wide ceiling on a marking point's height (Nav2's default is 2.0).
        max_obstacle_height: 3.0
        combination_method: 1
        observation_sources: obstacles ground
        obstacles:
          topic: /ugv1/farsight/obstacles
          data_type: "PointCloud2"
          marking: true
          clearing: false
          # An obstacle without measured disparity is placed at its foot, on the
          # ground plane (height 0): the height window must include it, and farsight's
          # plane may sit a little off the odom ground. Nav2's per-source defaults
          # (0, 0) would drop every point.
          min_obstacle_height: -1.0
          max_obstacle_height: 3.0
          # farsight's far field, out to its grid's farthest corner (hypot(40, 20) =
          # 44.7 m): Nav2's default obstacle_max_range 2.5 m would keep only the near field.
          obstacle_max_range: 45.0
          obstacle_min_range: 0.0
          raytrace_max_range: 45.5
          raytrace_min_range: 0.0
          observation_persistence: 0.0
          expected_update_rate: 0.0
          inf_is_valid: false
        ground:
          topic: /ugv1/farsight/ground
          data_type: "PointCloud2"
          marking: false
          clearing: true
          # Ground points are on the plane (height ~0): keep them for clearing.
          min_obstacle_height: -1.0
          max_obstacle_height: 3.0
          obstacle_max_range: 45.0
          obstacle_min_range: 0.0
          raytrace_max_range: 45.5
          raytrace_min_range: 0.0
          observation_persistence: 0.0
          expected_update_rate: 0.0
          inf_is_valid: false
      inflation_layer:
        plugin: "nav2_costmap_2d::InflationLayer"
        inflation_radius: 0.6
        cost_scaling_factor: 3.0
