# icl-ros: `make demo` and `make test` set up .venv/ from nothing, then do their job.
VENV    := .venv
PY      := $(VENV)/bin/python
STAMP   := $(VENV)/.installed
PKGS    := icl_common icl_instruction_node icl_sim_node icl_policy_node icl_bringup
SETUPS  := $(foreach p,$(PKGS),src/$(p)/setup.py)
# the real ros2 CLI and ros2 launch as wheels (../shared/ros2-tools/README.md); optional
ROS2_TOOLS ?= ../shared/ros2-tools
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST
export RMW_IMPLEMENTATION ?= rmw_fastrtps_cpp

.PHONY: venv test demo colcon bench bench-check clean

$(STAMP): requirements.txt $(SETUPS)
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -r requirements.txt
	$(PY) -m pip install -q --no-deps $(foreach p,$(PKGS),-e src/$(p))
	if [ -x $(ROS2_TOOLS)/install.sh ]; then $(ROS2_TOOLS)/install.sh $(VENV); \
	else echo "$(ROS2_TOOLS) absent: the ros2 CLI and ros2 launch tests will skip"; fi
	touch $(STAMP)

venv: $(STAMP)

test: venv
	$(PY) -m pytest

demo: venv
	$(VENV)/bin/icl demo

colcon: venv
	cd ros_ws && ../$(VENV)/bin/colcon build --base-paths src

bench: venv
	$(VENV)/bin/icl bench all

# the quick benchmarks against the committed results (about 1.5 min): run it before every stop
bench-check: venv
	$(VENV)/bin/icl bench check

clean:
	rm -rf ros_ws/build ros_ws/install ros_ws/log
