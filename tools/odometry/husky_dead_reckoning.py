# Dead reckoning of the real Husky recording (wheel speed from its odometry twist, yaw rate
# from its IMU gyro) against its GPS, for docs/simulator.md. Needs `pip install rosbags numpy`.
# python3 tools/odometry/husky_dead_reckoning.py
import numpy as np, math
from rosbags.highlevel import AnyReader
from pathlib import Path
p = Path(__file__).resolve().parents[3] / 'shared/data/real/rosbag1/robot_localization/husky_outdoor_gps_test1.bag'
imu, odo, fix = [], [], []
with AnyReader([p]) as r:
    for c, t, raw in r.messages():
        m = r.deserialize(raw, c.msgtype)
        s = m.header.stamp.sec + m.header.stamp.nanosec*1e-9
        if c.topic == '/imu/data':
            imu.append((s, m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z))
        elif c.topic.endswith('/odom'):
            q = m.pose.pose.orientation
            odo.append((s, m.twist.twist.linear.x, m.twist.twist.angular.z, m.pose.pose.position.x, m.pose.pose.position.y))
        elif c.topic == '/fix':
            fix.append((s, m.latitude, m.longitude))
imu, odo, fix = map(np.array, (imu, odo, fix))
print(len(imu), len(odo), len(fix))
lat0, lon0 = fix[0, 1], fix[0, 2]
R = 6378137.0
gx = np.radians(fix[:, 2]-lon0)*R*math.cos(math.radians(lat0))
gy = np.radians(fix[:, 1]-lat0)*R
def reckon(yaw_rate_of, scale=1.0):
    t = odo[:, 0]; x = y = 0.0; yaw = 0.0; out = [(t[0], 0, 0)]
    for i in range(1, len(odo)):
        dt = t[i]-t[i-1]
        w = yaw_rate_of(t[i])
        yaw += w*dt
        x += scale*odo[i, 1]*math.cos(yaw)*dt; y += scale*odo[i, 1]*math.sin(yaw)*dt
        out.append((t[i], x, y))
    return np.array(out)
def compare(track, name):
    # best rigid 2D alignment on the first 30 s (the initial heading is unknown), then error over time
    gxi = np.interp(track[:, 0], fix[:, 0], gx); gyi = np.interp(track[:, 0], fix[:, 0], gy)
    sel = track[:, 0] < track[0, 0]+40
    a = track[sel, 1:3]; b = np.stack([gxi[sel], gyi[sel]], 1)
    ac, bc = a-a.mean(0), b-b.mean(0)
    H = ac.T@bc; U, S, Vt = np.linalg.svd(H); Rm = (U@Vt).T
    if np.linalg.det(Rm) < 0: Vt[1] *= -1; Rm = (U@Vt).T
    al = (Rm@(track[:, 1:3]-a.mean(0)).T).T + b.mean(0)
    err = np.hypot(al[:, 0]-gxi, al[:, 1]-gyi)
    dist = np.concatenate([[0], np.cumsum(np.hypot(np.diff(gxi), np.diff(gyi)))])
    for T in (60, 120, 240, 390):
        i = np.searchsorted(track[:, 0]-track[0, 0], T)-1
        print(f'{name}: t={T}s dist={dist[i]:.0f} m err={err[i]:.1f} m ({100*err[i]/max(dist[i],1):.1f} %)')
wheel_yaw = lambda s: np.interp(s, odo[:, 0], odo[:, 2])
compare(reckon(wheel_yaw), 'wheel speed + wheel yaw rate')
# The IMU is mounted with gravity on its +y axis: the base's yaw rate is the gyro's y.
compare(reckon(lambda s: np.interp(s, imu[:, 0], imu[:, 2])), 'wheel speed + gyro yaw rate')
