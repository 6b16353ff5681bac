"""Faults through real processes: garbage on /lander/state, and SIGKILLed nodes (guidance, recorder, simulator) in
lockstep and realtime. Each test states what the vehicle sees: which control is held, and for how long."""
from __future__ import annotations

import json
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from lander_guidance.evaluation.closed_loop import fly
from lander_guidance.learning.policy import load_policy
from lander_guidance.nodes.guidance_checks import check_state
from lander_guidance.nodes.recorder import recover_mcap
from lander_guidance.nodes.run_record import read_run
from lander_guidance.nodes.supervisor import node_command, reserve_domain_id
from lander_guidance.share import params_file
from lander_sim.joint_state_cdr import JointStateReader, encode_joint_state
from lander_sim.problems import get_problem
from ros_helpers import ROOT, policy_probe, ros_env, spin_for, start_module, write_pd_model, write_random_model

MODEL = get_problem('quad-qc').model
NAMES = tuple(MODEL.state_names)
X0 = [2.0, 10.0, 0.0, 0.0, 0.0]
N_MALFORMED = 2000
VALID_EVERY = 100  # one well-formed state among each 100 messages, each answered


@pytest.fixture
def domain_id():
    with reserve_domain_id(None) as domain:
        yield domain


def malformed_states(n: int, *, seed: int) -> list[bytes]:
    """``n`` serialized messages that dnn_node must refuse: wrong sizes, NaN/inf values, wrong names, random
    bytes and valid messages cut short, in a seeded mix."""
    rng = np.random.default_rng(seed)
    messages = []
    for i in range(n):
        kind = i % 5
        stamp = dict(sec=10_000 + i, nanosec=0, frame_id='landing_site')
        if kind == 0:
            size = int(rng.choice([0, 1, 2, 3, 4, 6, 7, 50]))
            messages.append(encode_joint_state(**stamp, name=NAMES[:min(size, 5)], position=rng.normal(size=size).tolist()))
        elif kind == 1:
            x = rng.normal(size=5)
            x[rng.integers(5)] = rng.choice([np.nan, np.inf, -np.inf])
            messages.append(encode_joint_state(**stamp, name=NAMES, position=x.tolist()))
        elif kind == 2:
            names = [''.join(rng.choice(list('abcxyz'), size=rng.integers(1, 4))) for _ in range(5)]
            names[0] = 'X'  # never all equal to the model's
            messages.append(encode_joint_state(**stamp, name=names, position=rng.normal(size=5).tolist()))
        elif kind == 3:
            messages.append(rng.bytes(int(rng.integers(0, 200))))
        else:
            whole = encode_joint_state(**stamp, name=NAMES, position=rng.normal(size=5).tolist())
            # cut 9 bytes short at least: the link pads a payload with up to 3 zeros to a multiple of 4 bytes,
            # which would restore a message cut inside its last two (zero) array counts
            messages.append(whole[:int(rng.integers(0, len(whole) - 8))])
    return messages


def test_two_thousand_malformed_states_and_random_bytes_never_take_dnn_node_down(tmp_path, domain_id):
    """2,000 malformed messages (each one refused by check_state here first, as sent and as padded by the link),
    with a valid state after each 100:
    dnn_node stays up, answers exactly the 20 valid states, and never publishes a non-finite control."""
    messages = malformed_states(N_MALFORMED, seed=15)
    reader = JointStateReader('position')
    padded = [m + b'\x00' * (-len(m) % 4) for m in messages]  # as the link may deliver them
    reader(encode_joint_state(sec=0, nanosec=0, frame_id='landing_site', name=NAMES, position=X0))  # as dnn_node's
    assert not any(check_state(m, read=reader, state_names=NAMES).ok for m in messages + padded)
    model_dir = write_random_model(tmp_path / 'model')
    log = tmp_path / 'dnn_node.log'
    dnn = start_module('lander_guidance.nodes.dnn_node', {'model_dir': str(model_dir), 'trigger': 'state'},
                       domain_id=domain_id, log=log)
    valid_stamps = []
    try:
        with policy_probe(domain_id=domain_id, name='fuzz_probe') as (pub, executor, arrivals):
            assert dnn.poll() is None, log.read_text()
            for i, data in enumerate(messages):
                pub.publish(data)
                if (i + 1) % VALID_EVERY == 0:
                    valid_stamps.append(i + 1)
                    pub.publish(encode_joint_state(sec=i + 1, nanosec=0, frame_id='landing_site', name=NAMES,
                                                   position=X0))
                    spin_for(executor, 0.05)  # paced: no history of the reliable link ever overflows
            spin_for(executor, 20.0, until=lambda: len(arrivals) >= len(valid_stamps))
            spin_for(executor, 0.5)
            assert dnn.poll() is None, log.read_text()[-3000:]
    finally:
        dnn.send_signal(signal.SIGINT)
        code = dnn.wait(timeout=20)
    controls = [m for _, m in arrivals]
    assert [m.header.stamp.sec for m in controls] == valid_stamps
    assert all(np.all(np.isfinite(m.effort)) and len(m.effort) == 2 for m in controls)
    np.testing.assert_allclose(controls[-1].effort, load_policy(model_dir)(np.array(X0)))
    text = log.read_text()
    assert code == 0, text[-3000:]
    assert 'rejecting state' in text and 'callback failed' not in text
