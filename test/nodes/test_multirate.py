"""A vehicle that is not the suite's own, live: one IMU at 100 Hz (sensor_msgs/Imu), a 20 Hz
steering report in hand-wheel degrees with the SAE sign (geometry_msgs/Vector3Stamped, stamps
3 ms late), 50 Hz wheel speeds in rad/s (sensor_msgs/JointState, 7 ms late, with a dropout
bridged by odometry), a nav_msgs/Odometry speed: written as a bag, replayed offline through a
mapping file, and played by ``player`` (its own process, real time) into ``ekf_node`` (its own
process, ``mapping:=`` the same file, in namespace /car1).

The node makes the replay's steps: every estimate equals the offline replay's at the same
stamp (to 1e-9 relative; the same numbers, the node steps one sample at a time, the replay in
blocks), none is lost, the update rate is 50 Hz, no sample incomplete; the twist on
/car1/estimator/twist carries the state's u, v, p, r and their covariance."""
from __future__ import annotations

import math
import signal
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import yaml

from vehicle_estimator import bags
from vehicle_estimator import interface as I
from vehicle_estimator.nodes.launch import NodeProcess

from .reference import observed, spin_until

pytestmark = [pytest.mark.ros, pytest.mark.filterwarnings('ignore::DeprecationWarning:lark')]

ROOT = Path(__file__).resolve().parents[2]
EKF_PARAMS = ROOT / 'config' / 'ekf_node.yaml'
SENSORS = ('ax_front', 'ay_front', 'roll_rate', 'yaw_rate')
DURATION = 8.0                   # s of log
RATIO, RADIUS = 16.0, 0.31       # steering ratio, rolling radius
STEER_LAG, WHEEL_LAG = 3_000_000, 7_000_000     # ns: their stamps behind the IMU's
WHEEL_GAP = (3.0, 3.6)           # s without wheel speeds: the odometry fallback
NS = '/car1'
TIMEOUT = 60.0
STATES = ('u', 'v', 'p', 'r', 'roll')

MAPPING = {
    'format': 'vehicle_estimator/bag_mapping', 'version': 1,
    'description': 'an imaginary car: IMU at the front axle, steering report, joint-state wheel speeds',
    'time': {'step_on': '/imu/data'},
    'sensors': {
        'ax_front': {'topic': '/imu/data', 'field': 'linear_acceleration.x'},
        'ay_front': {'topic': '/imu/data', 'field': 'linear_acceleration.y'},
        'roll_rate': {'topic': '/imu/data', 'field': 'angular_velocity.x'},
        'yaw_rate': {'topic': '/imu/data', 'field': 'angular_velocity.z'},
    },
    'inputs': {
        'steer': {'topic': '/vehicle/steering', 'field': 'vector.z', 'scale': math.pi / 180 / RATIO,
                  'convention': 'SAE'},
        'w': {'front_left': {'topic': '/vehicle/joint_states', 'field': 'velocity[0]', 'scale': RADIUS},
              'front_right': {'topic': '/vehicle/joint_states', 'field': 'velocity[1]', 'scale': RADIUS},
              'fallback': {'from': 'vehicle_speed', 'topic': '/vehicle/odom', 'field': 'twist.twist.linear.x'}},
    },
}


def write_bag(sim, path):
    """The simulator run (100 Hz) as the imaginary car's drivers would publish it."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    T = store.types
    Header, Time, V3, Q = (T[f'{p}/msg/{n}'] for p, n in (('std_msgs', 'Header'), ('builtin_interfaces', 'Time'),
                                                           ('geometry_msgs', 'Vector3'), ('geometry_msgs', 'Quaternion')))
    Imu, V3S, Joints, Odom = (T[n] for n in ('sensor_msgs/msg/Imu', 'geometry_msgs/msg/Vector3Stamped',
                                             'sensor_msgs/msg/JointState', 'nav_msgs/msg/Odometry'))
    Pose, PoseC, Point = T['geometry_msgs/msg/Pose'], T['geometry_msgs/msg/PoseWithCovariance'], T['geometry_msgs/msg/Point']
    Twist, TwistC = T['geometry_msgs/msg/Twist'], T['geometry_msgs/msg/TwistWithCovariance']
    s = sim.sensors

    def hdr(st):
        return Header(Time(st // 1_000_000_000, st % 1_000_000_000), 'base_link')

    w = Writer(path, version=8, storage_plugin=StoragePlugin.MCAP)
    with w:
        conns = {t: w.add_connection(t, typ, typestore=store) for t, typ in (
            ('/imu/data', 'sensor_msgs/msg/Imu'), ('/vehicle/steering', 'geometry_msgs/msg/Vector3Stamped'),
            ('/vehicle/joint_states', 'sensor_msgs/msg/JointState'), ('/vehicle/odom', 'nav_msgs/msg/Odometry'))}

        def put(topic, stamp, msg, typ):
            w.write(conns[topic], stamp + 1_000_000, store.serialize_cdr(msg, typ))     # 1 ms transport
        for k in range(sim.N):
            st = 1_000_000_000 + int(round(k * sim.T * 1e9))
            z = np.zeros(9)
            put('/imu/data', st, Imu(hdr(st), Q(0.0, 0.0, 0.0, 1.0), z.copy(),
                                     V3(float(s['roll_rate'][k]), 0.0, float(s['yaw_rate'][k])), z.copy(),
                                     V3(float(s['ax_front'][k]), float(s['ay_front'][k]), 9.81), z.copy()),
                'sensor_msgs/msg/Imu')
            if k % 5 == 0:       # hand-wheel degrees, positive clockwise
                deg = -float(s['steer'][k]) * RATIO * 180 / math.pi
                put('/vehicle/steering', st + STEER_LAG, V3S(hdr(st + STEER_LAG), V3(0.0, 0.0, deg)),
                    'geometry_msgs/msg/Vector3Stamped')
            if k % 2 == 0:
                t = k * sim.T
                if not WHEEL_GAP[0] <= t < WHEEL_GAP[1]:
                    vel = np.array([s['wheel_speed_fl'][k], s['wheel_speed_fr'][k], s['wheel_speed_rl'][k],
                                    s['wheel_speed_rr'][k]], float) / RADIUS
                    put('/vehicle/joint_states', st + WHEEL_LAG, Joints(hdr(st + WHEEL_LAG), ['fl', 'fr', 'rl', 'rr'],
                                                                         np.zeros(4), vel, np.zeros(4)),
                        'sensor_msgs/msg/JointState')
                od = Odom(hdr(st + WHEEL_LAG), 'base_link', PoseC(Pose(Point(0.0, 0.0, 0.0), Q(0.0, 0.0, 0.0, 1.0)),
                                                                  np.zeros(36)),
                          TwistC(Twist(V3(float(sim.truth['u'][k]), 0.0, 0.0), V3(0.0, 0.0, 0.0)), np.zeros(36)))
                put('/vehicle/odom', st + WHEEL_LAG, od, 'nav_msgs/msg/Odometry')


@pytest.fixture(scope='module')
def car(tmp_path_factory):
    import vehicle_source_sim as vss

    from ..bags.helpers import config_dict
    d = tmp_path_factory.mktemp('car')
    sim = vss.simulate('cog_identification', seed=101, duration=DURATION, T=0.01)
    write_bag(sim, d / 'log')
    (d / 'mapping.yaml').write_text(yaml.safe_dump(MAPPING, sort_keys=False))
    (d / 'estimator.yaml').write_text(yaml.safe_dump(config_dict(SENSORS), sort_keys=False))
    offline = bags.replay(d / 'log', d / 'estimator.yaml', d / 'offline', mapping=d / 'mapping.yaml', plots=False)
    return SimpleNamespace(dir=d, sim=sim, offline=offline)


class Observer:
    def __init__(self, context):
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node

        from vehicle_estimator.nodes.messages import message_class, to_dict
        from vehicle_estimator.nodes.ros import reliable_qos

        self.node = Node('multirate_observer', context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.topics = {I.TOPIC_STATE: NS + I.TOPIC_STATE, I.TOPIC_PARAMETERS: NS + I.TOPIC_PARAMETERS,
                       I.TOPIC_TWIST: NS + I.TOPIC_TWIST}
        self.received = {k: [] for k in self.topics}
        self.subs = {k: self.node.create_subscription(message_class(I.MESSAGE_TYPES[k]), t,
                                                      lambda m, k=k: self.received[k].append(to_dict(m)),
                                                      reliable_qos(5000))
                     for k, t in self.topics.items()}
        self.diagnostics = []
        self.node.create_subscription(DiagnosticArray, I.TOPIC_DIAGNOSTICS, self._on_diag, reliable_qos(100))

    def _on_diag(self, msg):
        for st in msg.status:
            if st.name.endswith('ekf_node: filter'):
                self.diagnostics.append(SimpleNamespace(level=ord(st.level), message=st.message,
                                                        values={kv.key: kv.value for kv in st.values}))

    def spin_until(self, cond, what, procs, timeout=TIMEOUT):
        spin_until(self.executor, cond, what, procs, timeout, lambda: observed(self))

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()


@pytest.fixture(scope='module')
def live(ros_env, rclpy_context, car):
    obs = Observer(rclpy_context)
    logs = car.dir / 'logs'
    logs.mkdir()
    procs = []
    try:
        ekf = NodeProcess('ekf_node', ros_env, [
            '--params-file', str(EKF_PARAMS), '-r', f'__ns:={NS}', '-p', f'config:={car.dir / "estimator.yaml"}',
            '-p', f'mapping:={car.dir / "mapping.yaml"}', '-p', 'input_reliability:=reliable',
            '-p', 'sync_timeout:=2.0', '-p', 'topic_timeout:=3.0', '-p', 'stale_timeout:=5.0',
            '-p', 'diagnostics_period:=0.5'], log=logs / 'ekf_node.log', cwd=ROOT)
        procs.append(ekf)
        obs.spin_until(lambda: all(s.get_publisher_count() > 0 for s in obs.subs.values()), 'the EKF outputs', procs)
        player = NodeProcess('player', ros_env, args=[str(car.dir / 'log'), '--rate', '1', '--wait-subscribers', '1',
                                                      '--qos', 'reliable', '--depth', '1000'],
                             log=logs / 'player.log', cwd=ROOT)
        procs.append(player)
        obs.spin_until(lambda: player.poll() is not None, 'playing the log', procs, timeout=TIMEOUT + DURATION)
        n = car.offline.steps
        obs.spin_until(lambda: len(obs.received[I.TOPIC_STATE]) >= n and len(obs.received[I.TOPIC_TWIST]) >= n,
                       'the last estimates', procs, timeout=15)
        k = len(obs.diagnostics)
        obs.spin_until(lambda: len(obs.diagnostics) > k + 1, 'the diagnostics after the end', procs, timeout=10)
        yield SimpleNamespace(received={k: list(v) for k, v in obs.received.items()}, diagnostics=list(obs.diagnostics),
                              player_rc=player.poll(), log=ekf.output())
    finally:
        for p in procs:
            p.stop(signal.SIGTERM)
        obs.close()


def by_stamp(msgs):
    return {I.stamp_ns(m['header']): m for m in msgs}


def test_the_live_node_gives_the_offline_replay_of_its_log(live, car):
    tab = car.offline.table
    assert live.player_rc == 0
    got = by_stamp(live.received[I.TOPIC_STATE])
    stamps = [int(s) for s in tab['stamp_ns']]
    assert sorted(got) == stamps                                     # the same steps, none lost
    for name in STATES:
        np.testing.assert_allclose([got[s][name] for s in stamps], tab[name], rtol=1e-9, atol=1e-12, err_msg=name)
        np.testing.assert_allclose([got[s][f'{name}_std'] for s in stamps], tab[f'{name}_std'], rtol=1e-9, atol=1e-15)
    params = by_stamp(live.received[I.TOPIC_PARAMETERS])
    for i, name in enumerate(('h', 'b')):
        np.testing.assert_allclose([params[s]['parameters'][i]['value'] for s in stamps], tab[name], rtol=1e-9)
    assert np.all(np.diff(stamps) == 20_000_000)                     # 50 Hz steps from the 100 Hz IMU


def test_the_node_reports_50_hz_and_no_incomplete_sample(live, car):
    d = live.diagnostics[-1].values
    running = [float(x.values['update_rate_hz']) for x in live.diagnostics if float(x.values['update_rate_hz']) > 0]
    assert running and abs(float(np.median(running)) - 50.0) < 2.5, running
    assert d['step_topic'] == '/imu/data' and d['step_period_ms'] == '20.00'
    assert int(d['samples_incomplete']) == 0 and int(d['sync_timeouts']) == 0 and int(d['messages_late_dropped']) == 0
    assert int(d['samples_processed']) == car.offline.steps
    assert int(d['messages_decimated']) == car.offline.summary['steps']['decimated']
    assert not any('steps every' in x.message for x in live.diagnostics)


def test_the_twist_is_the_state_with_its_covariance(live):
    states = by_stamp(live.received[I.TOPIC_STATE])
    twists = by_stamp(live.received[I.TOPIC_TWIST])
    assert sorted(twists) == sorted(states)
    for stamp, tw in list(twists.items())[::25]:
        st = states[stamp]
        lin, ang = tw['twist']['twist']['linear'], tw['twist']['twist']['angular']
        assert (lin['x'], lin['y'], ang['x'], ang['z']) == (st['u'], st['v'], st['p'], st['r'])
        names = st['state_names']
        P = np.asarray(st['covariance']).reshape(len(names), len(names))
        C = np.asarray(tw['twist']['covariance']).reshape(6, 6)
        idx = [names.index(n) for n in ('u', 'v', 'p', 'r')]
        np.testing.assert_array_equal(C[np.ix_([0, 1, 3, 5], [0, 1, 3, 5])], P[np.ix_(idx, idx)])
        assert C[2, 2] == C[4, 4] == I.UNESTIMATED_VARIANCE and tw['header']['frame_id'] == 'base_link'


def test_the_namespace_and_the_mapping_reach_the_node(live, car):
    line = next(x for x in live.log.splitlines() if 'steps on' in x)
    assert str(car.dir / 'mapping.yaml') in line and 'steps on /imu/data' in line
    assert f'{NS}/estimator/state' in line and f'{NS}/estimator/twist' in line
