"""A node-shaped example for ROS 2 (rclpy): salon's engine fed by the robot's topics, its costmap
published as nav_msgs/OccupancyGrid. Adapt the topic names, the frame and `describe_points`
(where your backbone and codebook turn camera pixels under the lidar points into descriptors).

    python3 python/examples/ros2_node.py          # needs a ROS 2 installation (rclpy)

The message conversions are plain functions of arrays, so they run (and are tested) without ROS.
The engine's quaternions are (w, x, y, z); ROS messages hold (x, y, z, w).
"""

import numpy as np

import salon

FULL_COST = 1.0  # the cost drawn as 100 (occupied) in the OccupancyGrid


def occupancy_data(maps, full_cost=FULL_COST):
    """The costmap as OccupancyGrid data, as `salon replay` writes it: row-major from the south-west
    cell (as the grid's `info.origin` and ROS expect), round(100 * cost / full_cost) clamped to
    0-100 (halves away from zero), -1 where never seen. Out-of-distribution cells already carry the
    lethal cost."""
    known = maps.known & np.isfinite(maps.cost)
    scaled = np.floor(100.0 * np.clip(maps.cost.astype(np.float64) / full_cost, 0.0, 1.0) + 0.5)
    data = np.where(known, scaled, -1).astype(np.int8)
    return data.ravel().tolist()


def wxyz(q):
    """A ROS geometry_msgs/Quaternion as the engine's (w, x, y, z)."""
    return [q.w, q.x, q.y, q.z]


def xyz_of_cloud(cloud):
    """(n, 3) float64 points of a sensor_msgs/PointCloud2 with float32 x, y, z fields."""
    offsets = {f.name: f.offset for f in cloud.fields}
    raw = np.frombuffer(bytes(cloud.data), dtype=np.uint8).reshape(-1, cloud.point_step)
    take = lambda name: raw[:, offsets[name]:offsets[name] + 4].copy().view("<f4").ravel()
    return np.stack([take("x"), take("y"), take("z")], axis=1).astype(np.float64)


def main():
    import rclpy
    from nav_msgs.msg import OccupancyGrid, Odometry
    from rclpy.node import Node
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import Imu, PointCloud2

    class SalonNode(Node):
        def __init__(self):
            super().__init__("salon")
            self.engine = salon.Engine(k=8)
            self.create_subscription(Odometry, "/odom", self.on_odometry, qos_profile_sensor_data)
            self.create_subscription(Imu, "/imu", self.on_imu, qos_profile_sensor_data)
            self.create_subscription(PointCloud2, "/points_in_odom", self.on_points, qos_profile_sensor_data)
            self.publisher = self.create_publisher(OccupancyGrid, "/salon/costmap", 1)
            self.create_timer(0.2, self.on_timer)  # maps at 5 Hz
            self.last_ns = None

        def stamp_ns(self, header):
            return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec

        def on_odometry(self, m):
            t = self.stamp_ns(m.header)
            p, v, w = m.pose.pose.position, m.twist.twist.linear, m.twist.twist.angular
            self.engine.push_odometry(t, [p.x, p.y, p.z], wxyz(m.pose.pose.orientation), [v.x, v.y, v.z],
                                      [w.x, w.y, w.z])
            self.last_ns = t

        def on_imu(self, m):
            a, g = m.linear_acceleration, m.angular_velocity
            self.engine.push_imu(self.stamp_ns(m.header), [a.x, a.y, a.z], [g.x, g.y, g.z])

        def on_points(self, m):
            points = xyz_of_cloud(m)
            descriptors = self.describe_points(points)
            if descriptors is not None:
                self.engine.push_points(self.stamp_ns(m.header), points, descriptors)

        def describe_points(self, points):
            """Your backbone here: project `points` into the latest camera image, take the feature
            under each, and return `codebook.descriptors(features)` ((n, 8) float32)."""
            return None

        def on_timer(self):
            if self.last_ns is None:
                return
            maps = self.engine.update(self.last_ns)
            grid = OccupancyGrid()
            grid.header.frame_id = "odom"
            grid.header.stamp = self.get_clock().now().to_msg()
            grid.info.resolution = maps.resolution_m
            grid.info.height, grid.info.width = maps.cost.shape
            grid.info.origin.position.x, grid.info.origin.position.y = maps.origin_m
            grid.info.origin.orientation.w = 1.0
            grid.data = occupancy_data(maps)
            self.publisher.publish(grid)

    rclpy.init()
    rclpy.spin(SalonNode())


if __name__ == "__main__":
    main()
