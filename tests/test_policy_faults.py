"""Faults under a running policy node: malformed frames, bad checkpoints, resets, a sim restart."""
from __future__ import annotations

import os
import shutil
import signal

import numpy as np
import pytest
from sensor_msgs.msg import Image
from std_msgs.msg import String
from std_srvs.srv import Trigger

from icl_common.core import topics
from icl_common.ros.nodes import LATCHED_QOS
from icl_sim_node.core.sim_state import SimState
from policy_fixtures import TINY_SIM_SEED, last_status, paper_plan_json, ros_args, start_graph, states_of
from ros_harness import NodeProcess, wait_for_subscribers

pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.timeout(150)]
SIM_ARGS = ros_args(seed=TINY_SIM_SEED)


def malformed_images(count: int, seed: int = 0) -> list[Image]:
    """``count`` frames the policy must reject: wrong encodings, sizes, steps and data lengths."""
    rng = np.random.default_rng(seed)
    frames = []
    for index in range(count):
        kind = index % 5
        size = int(rng.choice([0, 1, 64, 127, 129, 224])) if kind == 1 else 128
        frame = Image(height=size, width=size, encoding="rgb8", step=size * 3)
        if kind == 0:
            frame.encoding = str(rng.choice(["bgr8", "mono8", "rgba8", "16UC1", "", "jpeg"]))
        elif kind == 2:
            frame.step = size * 3 - 1 - int(rng.integers(0, 10))
        elif kind == 3:
            frame.height = int(rng.integers(1, 400))  # data below is of a 128 x 128 image
        data_size = 128 * 128 * 3 if kind != 4 else int(rng.integers(0, 128 * 128 * 3))
        frame.data = rng.integers(0, 256, data_size, dtype=np.uint8).tobytes()
        frames.append(frame)
    return frames


def actions_of(received: dict, episode: int | None = None) -> list[SimState]:
    """The sim's answers to actions (of one episode, if given)."""
    return [s for s in states_of(received["states"])
            if s.event == "action" and (episode is None or s.episode == episode)]


def test_hundreds_of_malformed_frames_are_skipped_and_good_ones_still_acted_on(ros_domain, ros_client,
                                                                               tiny_checkpoint):
    bad = malformed_images(400)
    with NodeProcess("sim_node", ros_domain, SIM_ARGS), \
            NodeProcess("policy_node", ros_domain, ros_args(checkpoint=tiny_checkpoint, max_steps=10_000)) as policy:
        received, plan_pub = start_graph(ros_client)
        camera = ros_client.node.create_publisher(Image, topics.CAMERA_TOPIC, LATCHED_QOS)  # as the sim's
        wait_for_subscribers(ros_client, plan_pub, count=2)
        wait_for_subscribers(ros_client, camera, count=1)  # the policy
        plan_pub.publish(String(data=paper_plan_json()))
        ros_client.spin_until(lambda: last_status(received).get("step", 0) >= 3, 60, "the policy to act")
        for start in range(0, len(bad), 20):  # bursts between the sim's good frames
            for frame in bad[start:start + 20]:
                camera.publish(frame)
            ros_client.spin_for(0.05)
        steps_after_burst = last_status(received)["step"]
        ros_client.spin_until(lambda: last_status(received).get("step", 0) >= steps_after_burst + 10, 60,
                              "ten more decisions on the sim's good frames")
        assert policy.alive(), policy.log()[-2000:]
        assert last_status(received)["skipped_frames"] >= 100, "most malformed frames reached it and were skipped"
        assert "skipped frame" in policy.log()
        # the sim executed its decisions (its answers may still be on the way on a loaded machine)
        ros_client.spin_until(lambda: len(actions_of(received)) >= last_status(received)["step"] - 1, 30,
                              "the sim's answers to the policy's decisions")


def test_missing_then_corrupt_checkpoint_is_waited_out_then_each_good_file_is_loaded(ros_domain, ros_client,
                                                                                     tiny_checkpoint, tmp_path):
    path = tmp_path / "model.pt"
    with NodeProcess("sim_node", ros_domain, SIM_ARGS), \
            NodeProcess("policy_node", ros_domain, ros_args(checkpoint=path, reload_period=0.2)) as policy:
        received, plan_pub = start_graph(ros_client)
        wait_for_subscribers(ros_client, plan_pub, count=2)
        plan_pub.publish(String(data=paper_plan_json()))
        ros_client.spin_until(lambda: "does not exist" in policy.log(), 60, "the missing-file message")
        path.write_bytes(b"not a checkpoint" * 100)
        # the message itself: the test's folder name has "corrupt" in it, which the node logs at start
        ros_client.spin_until(lambda: "it is corrupt or truncated" in policy.log(), 30, "the corrupt-file message")
        assert policy.alive() and not actions_of(received), "no policy, no action"
        temporary = tmp_path / ".model.pt.tmp"
        shutil.copyfile(tiny_checkpoint, temporary)
        os.replace(temporary, path)  # as save_checkpoint writes: complete file, then rename
        ros_client.spin_until(lambda: last_status(received).get("step", 0) >= 3, 60, "the policy to act")
        assert last_status(received)["checkpoint_loads"] == 1
        shutil.copyfile(tiny_checkpoint, temporary)
        os.utime(temporary, ns=(path.stat().st_mtime_ns + 10**9,) * 2)
        os.replace(temporary, path)  # a new version of the file
        ros_client.spin_until(lambda: last_status(received).get("checkpoint_loads") == 2, 30, "the reload")
        assert policy.alive()


def test_sim_reset_mid_episode_starts_a_new_episode_without_doubled_actions(ros_domain, ros_client,
                                                                           tiny_checkpoint):
    with NodeProcess("sim_node", ros_domain, SIM_ARGS), \
            NodeProcess("policy_node", ros_domain, ros_args(checkpoint=tiny_checkpoint, max_steps=25)):
        received, plan_pub = start_graph(ros_client)
        reset = ros_client.node.create_client(Trigger, topics.SIM_RESET_SERVICE)
        wait_for_subscribers(ros_client, plan_pub, count=2)
        plan_pub.publish(String(data=paper_plan_json()))
        ros_client.spin_until(lambda: last_status(received).get("step", 0) >= 5, 60, "five decisions")
        episodes = last_status(received)["episode"]
        assert ros_client.call(reset, Trigger.Request()).success
        ros_client.spin_until(lambda: last_status(received)["episode"] > episodes and last_status(received)["done"],
                              60, "the policy to finish the new episode")
        episode = [s for s in states_of(received["states"]) if s.event == "reset"][-1].episode  # the sim's id
        ros_client.spin_until(lambda: len(actions_of(received, episode)) >= 25, 10, "the sim's last answers")
        ros_client.spin_for(1.0)
        new_episode = actions_of(received, episode)
        assert last_status(received)["reason"] == "max_steps" and last_status(received)["step"] == 25
        # 25 decisions of the new episode, plus at most the one sent just before the reset
        assert 25 <= len(new_episode) <= 26, len(new_episode)
        assert [a.episode_step for a in new_episode] == list(range(1, len(new_episode) + 1))


def test_policy_resumes_on_the_first_frame_of_a_restarted_sim(ros_domain, ros_client, tiny_checkpoint):
    with NodeProcess("policy_node", ros_domain, ros_args(checkpoint=tiny_checkpoint, max_steps=10_000)) as policy:
        received, plan_pub = start_graph(ros_client)
        plan_pub.publish(String(data=paper_plan_json()))  # latched: the sims get it when they come
        with NodeProcess("sim_node", ros_domain, SIM_ARGS) as first_sim:
            ros_client.spin_until(lambda: len(actions_of(received)) >= 5, 60, "the policy to act on the first sim")
            first_sim.stop(signal.SIGKILL)
        before = len(received["states"])
        with NodeProcess("sim_node", ros_domain, SIM_ARGS):
            def new_sim_actions() -> list[SimState]:
                return [s for s in states_of(received["states"][before:]) if s.event == "action"]
            ros_client.spin_until(lambda: len(new_sim_actions()) >= 5, 60, "the policy to act on the new sim")
            assert new_sim_actions()[0].step < 10, "the new sim counts from 1: these are its first actions"
        assert policy.alive()
        assert "sim restart" in policy.log()


@pytest.mark.parametrize("how", ["-p", "--params-file"])
def test_an_empty_checkpoint_parameter_means_the_shipped_model(ros_domain, tmp_path, how):
    """``config/policy.yaml`` (the launch file's policy parameters) holds ``checkpoint: ""``."""
    from icl_policy_node.ros.policy_node import PolicyNode
    from icl_policy_node.ros.shipped_checkpoint import shipped_checkpoint_path
    from ros_harness import node_in_process

    if how == "-p":
        args = ("-p", "checkpoint:=''")
    else:
        (tmp_path / "policy.yaml").write_text('icl_policy:\n  ros__parameters:\n    checkpoint: ""\n')
        args = ("--params-file", str(tmp_path / "policy.yaml"))
    with node_in_process(ros_domain, lambda context: PolicyNode(context=context), *args) as node:
        assert node.config.checkpoint == ""
        assert node.watcher.path == shipped_checkpoint_path() and node.watcher.loads == 1 and node.watcher.policy
