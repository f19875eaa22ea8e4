"""Safe by meaning: engagement churn in the lockstep SIL, the envelope table, DDS domains.

* 100 Hz enable/disable plus reset_observer through the controller's real services for 10 s
  in the section VI wind with the -20 % model error, on the SIL's realistic plant: the rate
  limits refuse almost all of it and a reset keeps the learned hover thrust, so the hover height
  stays within 4 cm of the reference (it used to walk down to the ground) and the lemniscate
  does not descend.
* The validated region and the thrust envelope of :mod:`quadrnn_ros.control.envelope`.
"""

import math

import numpy as np
import pytest
from quadrnn_ros.control import envelope
from quadrnn_ros.tools import sil

CHURN_START = 2.0
CHURN_END = 12.0


class Churn:
    """Calls ~/enable (alternating false/true) and ~/reset_observer every 10 ms of sim time."""

    def __init__(self):
        self.clients = None
        self.next_t = CHURN_START
        self.count = 0
        self.futures = {'enable': [], 'reset': []}

    def __call__(self, nodes):
        from std_srvs.srv import SetBool, Trigger
        if self.clients is None:
            recorder = nodes['recorder']
            self.clients = (recorder.create_client(SetBool, '/controller/enable'),
                            recorder.create_client(Trigger, '/controller/reset_observer'))
        t = nodes['sim'].autopilot.time
        if not CHURN_START <= t < CHURN_END or t < self.next_t - 1e-9:
            return
        self.next_t += 0.01
        self.count += 1
        enable, reset = self.clients
        self.futures['enable'].append(enable.call_async(SetBool.Request(
            data=bool(self.count % 2 == 0))))
        self.futures['reset'].append(reset.call_async(Trigger.Request()))

    def accepted(self, name):
        return sum(1 for f in self.futures[name] if f.done() and f.result().success)

    def answered(self, name):
        return sum(1 for f in self.futures[name] if f.done())


def churn_flight(trajectory):
    churn = Churn()
    flight = sil.fly({'trajectory': trajectory}, duration=CHURN_END + 1.0, seed=0, hook=churn)
    assert churn.count == pytest.approx(1000, abs=2)
    assert churn.answered('enable') >= 990 and churn.answered('reset') >= 990
    # At most one state change per 0.5 s and one reset per 1 s got through.
    assert 10 <= churn.accepted('reset') <= 11
    changes = sum(1 for f in churn.futures['enable']
                  if f.done() and f.result().success and f.result().message in (
                      'enabled', 'disabled'))
    assert 15 <= changes <= 21
    during = flight.time >= CHURN_START
    error = (flight.position - flight.ref_position)[during]
    assert np.all(np.isfinite(error))
    # Each accepted disable hands the vehicle over with one brake setpoint (it holds instead
    # of flying the last attitude command open loop for the autopilot's 0.5 s timeout).
    assert flight.metrics['failsafe_activations'] >= changes // 2
    return error, flight.position[during, 2]


@pytest.mark.ros
@pytest.mark.slow
def test_enable_and_reset_churn_at_100_hz_keeps_the_hover_height():
    # Measured (seed 0): horizontal 17.4 cm (each accepted disable brakes in the wind), height
    # 2.3 cm; bounds 1.5 times that (which calls get through depends on the service timing).
    error, _ = churn_flight({'shape': 'hover', 'position': [0.0, 0.0, 2.0]})
    assert np.abs(error[:, :2]).max() <= 0.27
    assert np.abs(error[:, 2]).max() <= 0.04


@pytest.mark.ros
@pytest.mark.slow
def test_enable_and_reset_churn_on_the_lemniscate_never_walks_the_vehicle_down():
    # Measured (seed 0): horizontal 121.0 cm (braked while the reference moves on: each 0.5 s
    # enabled window starts behind the reference, and behind the attitude loop's 100 ms of delay
    # it catches up less, 0.35 m/s on average against 0.42 m/s behind ETH's faster-acting
    # loop), height 16.1 cm, mean height error +7.6 cm (above the path: the enabled windows
    # climb, the reset churn alone does not), lowest 1.99 m; bounds 1.5 times the errors.
    error, height = churn_flight({'shape': 'lemniscate'})
    assert np.abs(error[:, :2]).max() <= 1.82
    assert np.abs(error[:, 2]).max() <= 0.25
    assert abs(np.mean(error[:, 2])) < 0.115
    assert height.min() > 1.9


def test_the_thrust_envelope_straddles_hover_both_ways():
    hover = 18.5
    assert envelope.thrust_problem(1.4, 110.0, hover) is None
    assert 'floor' in envelope.thrust_problem(55.6, 110.0, hover)
    assert 'floor' in envelope.thrust_problem(0.71 * hover, 110.0, hover)
    assert envelope.thrust_problem(0.7 * hover, 1.3 * hover, hover) is None
    assert 'ceiling' in envelope.thrust_problem(1.0, 1.29 * hover, hover)


def test_gains_outside_the_validated_region_are_refused_or_flagged():
    rnn = {'neurons': 5, 'eta_v': 5.0, 'eta_delta': 10.0, 'eta_b': 0.05, 'eta_c': 0.05,
           'eta_w': 0.05, 'weight_bound': 50.0, 'sigma': 0.0, 'init_range': 1.0}
    shipped = {'k1': [2.0, 2.0, 2.0], 'k2': [3.0, 3.0, 3.0], 'chi': [1.0, 1.0, 1.0],
               **{f'expert.rnn.{key}': value for key, value in rnn.items()}}
    assert envelope.gains_problem(shipped) == (None, None)
    for name, value in (('k1', [50.0, 50.0, 50.0]), ('k2', [2.0, 2.0, 0.1]),
                        ('expert.rnn.eta_v', 1000.0), ('expert.rnn.eta_delta', 100.0),
                        ('expert.rnn.weight_bound', 1.0e6), ('expert.rnn.neurons', 50),
                        ('expert.rnn.eta_b', 2.0)):
        refusal, warning = envelope.gains_problem({**shipped, name: value})
        assert refusal is not None and warning is None
        assert refusal.startswith(f'{name} = ') and 'validated' in refusal
        assert 'allow_unvalidated_gains' in refusal and '\n' not in refusal
        refusal, warning = envelope.gains_problem({**shipped, name: value},
                                                  allow_unvalidated=True)
        assert refusal is None and name in warning
    # The observer's rates do not matter to the laws without observer.
    assert envelope.gains_problem({**shipped, 'expert.rnn.eta_v': 1000.0},
                                  'classical') == (None, None)
    assert envelope.gains_problem({**shipped, 'k1': [50.0] * 3}, 'pid') == (None, None)
    # The lead on the reference jerk: validated up to 0.2 1/s, and only the rnn law flies it.
    assert envelope.gains_problem({**shipped, 'expert.reference_lead_rate': 0.2}) == (None, None)
    assert envelope.gains_problem({**shipped, 'expert.reference_lead_rate': 0.5})[0].startswith(
        'expert.reference_lead_rate = 0.5 outside the validated [0, 0.2]')
    for law in ('classical', 'pid'):
        assert envelope.gains_problem({**shipped, 'expert.reference_lead_rate': 0.5},
                                      law) == (None, None)


def test_altitude_floor():
    assert envelope.altitude_problem(0.5, 0.5) is None
    assert 'below min_altitude' in envelope.altitude_problem(-98.0, 0.5)
    assert envelope.altitude_problem(math.nan, 0.5) is not None


def test_campaign_domains_come_from_the_option_or_ros_domain_id():
    from quadrnn_ros.tools import campaign, campaign_run
    assert campaign.parse_domains('20-29') == tuple(range(20, 30))
    assert campaign.parse_domains('5,20-22') == (5, 20, 21, 22)
    for bad, words in (('20-', 'look like'), ('x', 'look like'), ('29-20', 'empty'),
                       ('100-103', 'invalid ROS domain ids [102, 103]'), ('4,4', 'repeat')):
        with pytest.raises(ValueError, match=words.replace('[', r'\[').replace(']', r'\]')):
            campaign.parse_domains(bad)
    # --domains: the first ones for the workers, the rest spares.
    assert campaign.domain_pool(3, campaign.parse_domains('20-24')) == ([20, 21, 22], [23, 24])
    with pytest.raises(ValueError, match='3 workers need 3 domains'):
        campaign.domain_pool(3, (20, 21))
    # ROS_DOMAIN_ID = N: N and the ids after it, one per worker.
    assert campaign.domain_pool(4, environ={'ROS_DOMAIN_ID': '61'}) == ([61, 62, 63, 64], [])
    with pytest.raises(ValueError, match='not valid ROS domains'):
        campaign.domain_pool(3, environ={'ROS_DOMAIN_ID': '100'})
    with pytest.raises(ValueError, match='integer'):
        campaign.domain_pool(1, environ={'ROS_DOMAIN_ID': 'abc'})
    # Two campaigns with distinct domains never share one.
    first, _ = campaign.domain_pool(4, campaign.parse_domains('20-23'))
    second, _ = campaign.domain_pool(4, environ={'ROS_DOMAIN_ID': '30'})
    assert not set(first) & set(second)
    # Neither: the fixed pool, from a PID-derived offset, all distinct.
    assigned, spares = campaign.domain_pool(5, environ={})
    assert len(set(assigned + spares)) == len(campaign_run.DOMAIN_POOL) and len(assigned) == 5
    # The command line refuses a bad --domains with status 2 before running anything.
    with pytest.raises(SystemExit) as exit_info:
        campaign.main(['--domains', '300-301'])
    assert exit_info.value.code == 2
