"""The experiment harness: the paper's suites, their runner (process pool or Ray), the SB3 peer and the
reports. It builds on :mod:`icl_policy_node.training`; nothing in training imports it."""
