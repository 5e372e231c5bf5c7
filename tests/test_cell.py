"""The ROS 2 cell with real processes and real DDS on loopback (each test its own domain)."""

import json
import subprocess
import sys

import numpy as np
import pytest
import rclpy
import yaml
from rclpy.node import Node

from pmech_ros.interfaces.contract import TOPICS, as_yaml, resolved
from pmech_ros.core import params as P
from pmech_ros.core import simulation as sim
from tests.conftest import PAPER, ROOT
from tests.rosutil import finish, new_domain, pmech, start_node, stop, wait_for

DURATION = "1.2"  # covers the first type-II crossing (0.775 s) and the handover back


@pytest.fixture(scope="module")
def offline():
    p = P.override(P.load_file(PAPER), **{"simulation.duration_s": float(DURATION)})
    return sim.simulate(p)


def assert_same_run(summary, reference):
    assert summary["cell"]["steps_recorded"] == summary["cell"]["steps_expected"], summary["cell"]
    for key in ("max_tracking_error_m", "rms_tracking_error_m"):
        assert summary[key] == pytest.approx(reference[key], abs=1e-9, rel=0)
    for key in ("peak_main_torque_nm", "peak_aux_torque_nm", "peak_requested_main_torque_nm"):
        assert np.allclose(summary[key], reference[key], atol=1e-9, rtol=0)
    assert summary["handovers"] == reference["handovers"], summary["cell"]
    assert summary["singular_crossings"] == reference["singular_crossings"]


@pytest.fixture(scope="module")
def lockstep_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("cell")
    r = pmech(new_domain(), "run", "--config", str(PAPER), "--out", str(out), "--duration",
              DURATION, "--quiet")
    assert r.returncode == 0, r.stderr + r.stdout
    return out


def test_lockstep_run_equals_offline_simulation(lockstep_run, offline):
    summary = json.loads((lockstep_run / "summary.json").read_text())
    assert_same_run(summary, offline[0])
    rows = np.loadtxt(lockstep_run / "timeseries.csv", delimiter=",", skiprows=1)
    assert rows.shape == offline[1].shape
    assert np.max(np.abs(rows - offline[1])) <= 1e-9
    assert len(summary["handovers"]) == 1


def test_every_node_says_when_only_its_teardown_is_left(lockstep_run, tmp_path):
    """The mark the launcher uses to tell a node that hung destroying its DDS participant
    (seen twice in about 150 runs: killed after 10 s, nothing lost) from one that failed."""
    from pmech_ros.cli import run as launch
    from pmech_ros.nodes import TEARDOWN_MARK
    summary = json.loads((lockstep_run / "summary.json").read_text())
    assert summary["cell"]["killed_in_teardown"] == []
    names = ("recorder_node", "controller_node", "supervisor_node", "trajectory_node",
             "plant_node")
    # one log per process: the composed loop_container's holds four nodes
    logs = [p.read_text() for p in (lockstep_run / "logs").glob("*.log")]
    assert len(logs) == 2
    for name in names:
        mark = f"[{name}]: {TEARDOWN_MARK}"
        log = [text for text in logs if mark in text]
        assert len(log) == 1, name
        if name == "recorder_node":  # its bag is closed before
            assert log[0].index("bag closed") < log[0].index(mark)
    (tmp_path / "plant_node.log").write_text("[INFO] [plant_node]: progress 10/100\n")
    (tmp_path / "controller_node.log").write_text(f"[INFO] [controller_node]: {TEARDOWN_MARK}\n")
    (tmp_path / "loop_container.log").write_text(
        f"[INFO] [controller_node]: {TEARDOWN_MARK}\n[INFO] [plant_node]: progress 10/100\n")
    assert not launch.work_done(tmp_path, "plant_node", ["plant_node"])
    assert launch.work_done(tmp_path, "controller_node", ["controller_node"])
    # a container: only once every node in it is done
    assert launch.work_done(tmp_path, "loop_container", ["controller_node"])
    assert not launch.work_done(tmp_path, "loop_container", ["controller_node", "plant_node"])


def test_bag_is_readable_by_rosbags_anyreader(lockstep_run):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    steps = int(float(DURATION) * 1000) + 1
    with AnyReader([lockstep_run / "bag"], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as r:
        counts = {c.topic: c.msgcount for c in r.connections}
        assert counts["/joint_states"] >= steps and counts["/drive_command"] >= steps
        assert counts["/supervisor/state"] >= steps
        # the reference, streamed 100 ms ahead, topped up every 10 steps
        assert steps / 12 <= counts["/reference_horizon"] <= steps / 8 + 2
        conn = [c for c in r.connections if c.topic == "/reference_horizon"]
        horizons = [r.deserialize(raw, conn[0].msgtype) for _, _, raw in r.messages(conn)]
        horizon = horizons[0]
        assert list(horizon.joint_names) == ["q1", "q2", "phi1", "phi2", "x", "y"]
        # the whole horizon before the run (composed: the preroll), then a chunk at a time
        assert len(horizon.points) == 101 and horizon.points[1].time_from_start.nanosec == 10**6
        assert horizon.header.stamp.sec == horizon.header.stamp.nanosec == 0  # from step 0
        assert {len(h.points) for h in horizons[1:]} == {10}
        assert counts["/clock"] == pytest.approx(steps / 10, abs=2)  # 100 Hz of sim time
        assert "/clock" in counts and "/diagnostics" in counts and "/markers" in counts
        conn = [c for c in r.connections if c.topic == "/joint_states"]
        first = next(r.messages(connections=conn))
        msg = r.deserialize(first[2], conn[0].msgtype)
        assert list(msg.name) == ["q1", "q2", "phi1", "phi2"]
        assert msg.header.stamp.sec == 0 and msg.header.stamp.nanosec == 0
        qos = conn[0].ext.offered_qos_profiles
        # as rosbag2 records it: what the graph tells (DDS does not carry history/depth)
        assert qos and qos[0].reliability.name == "RELIABLE"
        assert qos[0].durability.name == "TRANSIENT_LOCAL"
        assert conn[0].digest.startswith("RIHS01_")


def test_cell_bag_decodes_by_rosbag2_jazzy_rules(lockstep_run):
    from tests.test_rosbag2_rules import check_bag_dir
    check_bag_dir(lockstep_run / "bag")


def test_bag_is_readable_by_the_mcap_reader_with_its_own_decoder(lockstep_run):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    meta = yaml.safe_load((lockstep_run / "bag" / "metadata.yaml").read_text())
    info = meta["rosbag2_bagfile_information"]
    assert info["version"] == 9 and info["storage_identifier"] == "mcap"
    path = lockstep_run / "bag" / info["relative_file_paths"][0]
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        assert header.profile == "ros2"
        summary = reader.get_summary()
        by_topic = {c.topic: c for c in summary.channels.values()}
        ch = by_topic["/drive_command"]
        assert ch.message_encoding == "cdr" and "offered_qos_profiles" in ch.metadata
        assert ch.metadata["topic_type_hash"].startswith("RIHS01_")
        schema = summary.schemas[ch.schema_id]
        assert schema.encoding == "ros2msg" and "=" * 80 + "\nMSG: std_msgs/Header" in \
            schema.data.decode()
        counted = {}
        for _, channel, _, decoded in reader.iter_decoded_messages(topics=["/drive_command"]):
            counted[channel.topic] = counted.get(channel.topic, 0) + 1
            assert len(decoded.effort) == 4 and all(abs(e) <= 60.0 for e in decoded.effort)
        stats = summary.statistics.channel_message_counts
        assert counted["/drive_command"] == stats[ch.id]
        assert "rosbag2" in [m.name for m in reader.iter_metadata()]
    per_topic = {t["topic_metadata"]["name"]: t["message_count"]
                 for t in info["topics_with_message_count"]}
    assert per_topic["/drive_command"] == counted["/drive_command"]


def test_lockstep_on_the_realistic_plant_equals_offline_to_the_bit(tmp_path):
    """The imperfect plant (seeded noise, quantisation, delays, compliance) and the
    controller's delay match run in the nodes exactly as offline: the plant node draws the
    encoders' noise once per step, whatever it republishes. The window compares each
    reading with the reference of its own step (with a one-period latency, against step k's
    it saw 0.7 mm at step 1 and stopped the cell)."""
    from pmech_ros.core import plant_file
    realistic = ROOT / "config" / "realistic.yaml"
    plant_path = ROOT / "config" / "plants" / "realistic.yaml"
    plant = plant_file.load(plant_path)
    # the geometry as calibrated (the model is the plant's): inside the following-error window
    calibrated = tmp_path / "calibrated.yaml"
    calibrated.write_text(yaml.safe_dump({"/**": {"ros__parameters": {"geometry": {
        k.split(".", 1)[1]: v for k, v in plant.geometry.items()}}}}))
    r = pmech(new_domain(), "run", "--config", str(PAPER), "--config", str(realistic),
              "--config", str(calibrated), "--plant", str(plant_path), "--out", str(tmp_path),
              "--duration", DURATION, "--quiet")
    assert r.returncode == 0, r.stderr + r.stdout
    p = plant_file.with_plant(P.override(P.load_files([PAPER, realistic, calibrated]), **{
        "simulation.duration_s": float(DURATION)}), plant)
    assert p.plant.geometry_error == (0.0,) * 10 and p.plant.mass_error_kg > 0
    summary, series = sim.simulate(p)
    sim.write_csv(str(tmp_path / "offline.csv"), series)  # the same text, byte for byte
    assert (tmp_path / "timeseries.csv").read_text() == (tmp_path / "offline.csv").read_text()
    assert summary["max_tracking_error_m"] > 5 * 1.55e-6  # the imperfections are there (12 um)


def test_single_process_gives_the_same_run(tmp_path, offline):
    r = pmech(new_domain(), "run", "--config", str(PAPER), "--out", str(tmp_path),
              "--duration", DURATION, "--single-process", "--quiet")
    assert r.returncode == 0, r.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["cell"]["processes"] == 1
    assert_same_run(summary, offline[0])


def test_two_cells_in_one_domain_under_two_namespaces(tmp_path, offline):
    import subprocess
    import sys

    from tests.rosutil import ros_env
    domain = new_domain()
    procs = [subprocess.Popen([sys.executable, "-m", "pmech_ros.cli.main", "run", "--config",
                               str(PAPER), "--out", str(tmp_path / ns), "--duration", DURATION,
                               "--namespace", ns, "--quiet"], cwd=ROOT, env=ros_env(domain),
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for ns in ("cell_a", "cell_b")]
    for p in procs:
        code, err = finish(p, 240)
        assert code == 0, err
    for ns in ("cell_a", "cell_b"):
        summary = json.loads((tmp_path / ns / "summary.json").read_text())
        assert summary["cell"]["namespace"] == ns
        assert_same_run(summary, offline[0])
        topics = yaml.safe_load((tmp_path / ns / "bag" / "metadata.yaml").read_text())
        names = [t["topic_metadata"]["name"]
                 for t in topics["rosbag2_bagfile_information"]["topics_with_message_count"]]
        assert f"/{ns}/joint_states" in names
        other = "cell_b" if ns == "cell_a" else "cell_a"
        assert not any(n.startswith(f"/{other}/") for n in names)


@pytest.fixture
def graph_node():
    domain = new_domain()
    rclpy.init(domain_id=domain)
    node = Node("pmech_test_probe")
    yield domain, node
    node.destroy_node()
    rclpy.shutdown()


def spin_until(node, cond, timeout=20.0):
    from rclpy.executors import SingleThreadedExecutor
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    ok = wait_for(lambda: (ex.spin_once(timeout_sec=0.05), cond())[1], timeout)
    ex.remove_node(node)
    return ok


def call(node, client, request, tries=6, each_s=5.0):
    """A service call's answer: asked again if none came within ``each_s`` (a service seen
    ready may not yet have matched this client's reply reader, and its answer is then lost;
    on a host held to one core's worth of CPU that lasted past 20 s). The calls here are
    parameter reads, listings and sets, which a second asking does not change."""
    for _ in range(tries):
        fut = client.call_async(request)
        if spin_until(node, fut.done, each_s):
            return fut.result()
        client.remove_pending_request(fut)
    raise AssertionError(f"no answer to {type(request).__name__} in {tries * each_s:g} s")


def test_params_file_and_overrides_reach_the_node(graph_node):
    domain, node = graph_node
    from rcl_interfaces.srv import GetParameters
    proc = start_node(domain, "supervisor_node", "--params-file", str(PAPER), "-p",
                      "supervisor.handover_torque_nm:=25.0", "-p", "dynamics.mass:=5")
    try:
        cli = node.create_client(GetParameters, "/supervisor_node/get_parameters")
        assert spin_until(node, lambda: cli.service_is_ready()), "no parameter service"
        v = call(node, cli, GetParameters.Request(names=[
            "supervisor.handover_torque_nm", "dynamics.mass", "supervisor.torque_limit_nm",
            "control.working_mode"])).values
        assert v[0].double_value == 25.0  # -p override
        assert v[1].integer_value == 5  # -p override, a YAML integer accepted for a float
        assert v[2].double_value == 60.0  # from the params file
        assert v[3].string_value == "out-out"
    finally:
        stop(proc)


@pytest.mark.parametrize("override, words, with_file", [
    ("dynamics.mass:=-1.0", ["dynamics.mass", "> 0"], True),
    ("control.working_mode:=sideways", ["control.working_mode", "out-out"], True),
    # (rcl itself drops a -p value whose type differs from the params file's, so no file here)
    ("supervisor.torque_limit_nm:=fast", ["supervisor.torque_limit_nm", "number"], False),
    ("realtime_priority:=120", ["realtime_priority", "<= 98"], True),
])
def test_bad_parameter_stops_the_node_at_start_naming_it(override, words, with_file):
    files = ["--params-file", str(PAPER)] if with_file else []
    proc = start_node(new_domain(), "controller_node", *files, "-p", override)
    code, out = finish(proc, 30)
    assert code == 2
    for w in words:
        assert w in out


def test_running_nodes_match_the_topic_contract(graph_node, tmp_path):
    domain, node = graph_node
    procs = [start_node(domain, n, "--params-file", str(PAPER),
                        *(["-p", "start_subscribers:=99"] if n == "plant_node" else []),
                        *(["-p", f"output:={tmp_path / 'bag'}"]
                          if n == "recorder_node" else []))
             for n in ("trajectory_node", "controller_node", "supervisor_node", "plant_node",
                       "recorder_node")]
    try:
        want = resolved("")

        def graph():
            out = {}
            for name in ("trajectory_node", "controller_node", "supervisor_node", "plant_node",
                         "recorder_node"):
                try:
                    pubs = node.get_publisher_names_and_types_by_node(name, "/")
                    subs = node.get_subscriber_names_and_types_by_node(name, "/")
                except Exception:
                    return None
                out[name] = ({t: ty for t, ty in pubs}, {t: ty for t, ty in subs})
            return out

        def complete():  # every endpoint the contract names, publishers and subscriptions
            g = graph()        # (a subscription can show in the graph after the publishers)
            return g is not None and all(
                topic in g[p][0] for topic, info in want.items() for p in info.publishers) \
                and all(topic in g[s][1] for topic, info in want.items()
                        for s in info.subscribers)

        assert spin_until(node, complete, 30), graph()
        g = graph()
        for topic, info in want.items():
            for p in info.publishers:
                assert g[p][0][topic] == [info.type], (topic, p)
            for s in info.subscribers:
                assert g[s][1][topic] == [info.type], (topic, s)
        # lockstep loses nothing: every loop subscription reliable (realtime: test_faults)
        for topic in ("/joint_states", "/reference", "/torque_request", "/drive_command"):
            infos = node.get_subscriptions_info_by_topic(topic)
            assert infos and all(i.qos_profile.reliability.name == "RELIABLE" for i in infos), \
                [(i.node_name, i.qos_profile.reliability.name) for i in infos]
        # and nothing undocumented on the pmech topics (the recorder listens to all of them)
        for name, (pubs, subs) in g.items():
            if name == "recorder_node":
                assert set(subs) == {t for t, i in want.items() if i.recorded}
                continue
            for topic in list(pubs) + list(subs):
                if topic.startswith("/rosout") or topic.startswith("/parameter_events"):
                    continue
                assert topic in want, (name, topic)
                role = "publishers" if topic in pubs else "subscribers"
                assert name in getattr(want[topic], role) or name in \
                    want[topic].publishers + want[topic].subscribers, (name, topic)
    finally:
        for p in procs:
            stop(p)


def test_msg_docs_yaml_is_the_contract():
    doc = yaml.safe_load((ROOT / "msg_docs" / "topics.yaml").read_text())
    assert doc["topics"] == as_yaml()
    text = (ROOT / "msg_docs" / "README.md").read_text()
    for topic in TOPICS:
        assert f"`{topic}`" in text


def test_safety_parameters_are_read_only_and_others_range_checked(graph_node):
    domain, node = graph_node
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    proc = start_node(domain, "supervisor_node", "--params-file", str(PAPER))
    try:
        cli = node.create_client(SetParameters, "/supervisor_node/set_parameters")
        assert spin_until(node, lambda: cli.service_is_ready())

        def set_double(name, value):
            return call(node, cli, SetParameters.Request(parameters=[Parameter(
                name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE,
                                                double_value=value))])).results[0]

        r = set_double("supervisor.torque_limit_nm", 500.0)  # safety: read-only
        assert not r.successful and "read-only" in r.reason
        r = set_double("supervisor.watchdog_s", 5.0)
        assert not r.successful
        r = set_double("supervisor.return_torque_nm", 45.0)  # above handover: no hysteresis
        assert not r.successful and "hysteresis" in r.reason
        r = set_double("supervisor.handover_torque_nm", 25.0)  # valid: applied
        assert r.successful
    finally:
        stop(proc)


@pytest.mark.parametrize("content, words", [
    ("/**:\n  ros__parameters:\n    dynamics:\n      mas: 50.0\n",
     ["unknown config key 'dynamics.mas'", "did you mean 'dynamics.mass'"]),
    ("/**:\n  ros__parameters:\n    control:\n      zeta: nan\n",
     ["control.zeta", "must be a finite number"]),
])
def test_a_node_refuses_a_params_file_the_cli_refuses_with_the_same_message(
        tmp_path, content, words):
    f = tmp_path / "bad.yaml"
    f.write_text(content)
    code, out = finish(start_node(new_domain(), "controller_node", "--params-file", str(f)), 30)
    cli = subprocess.run([sys.executable, "-m", "pmech_ros.cli.main", "simulate", "--config",
                          str(f), "--out", str(tmp_path / "o")], capture_output=True, text=True,
                         cwd=ROOT, timeout=60)
    assert code == 2 and cli.returncode == 2, (out, cli.stderr)
    node_msg = out.strip().splitlines()[-1].split("bad parameter: ", 1)[1]
    assert node_msg == cli.stderr.strip().split("pmech: error: ", 1)[1]
    assert all(w in node_msg for w in words) and "Traceback" not in out


def test_a_missing_params_file_is_one_line_exit_2(tmp_path):
    code, out = finish(start_node(new_domain(), "plant_node", "--params-file",
                                  str(tmp_path / "nope.yaml")), 30)
    assert code == 2 and "Traceback" not in out
    assert out.strip() == f"plant_node: bad parameter: config file {tmp_path / 'nope.yaml'}: " \
        "No such file or directory"


def test_each_node_declares_only_the_sections_it_reads(graph_node, tmp_path):
    """The recorder declares no geometry or gains, the markers no supervisor; the recorder
    still stores the run's parameters (its overrides) in the bag."""
    from rcl_interfaces.srv import ListParameters

    from pmech_ros.core import params as P
    from pmech_ros.nodes.recorder_node import RecorderNode
    domain, node = graph_node
    own = {"recorder_node": ["-p", f"output:={tmp_path / 'bag'}"], "markers_node": []}
    procs = {name: start_node(domain, name, "--params-file", str(PAPER), *args)
             for name, args in own.items()}
    try:
        for name in procs:
            cli = node.create_client(ListParameters, f"/{name}/list_parameters")
            assert spin_until(node, cli.service_is_ready), f"{name}: no parameter service"
            listed = call(node, cli, ListParameters.Request()).result.names
            declared = {n.split(".", 1)[0] for n in listed if "." in n}
            assert declared == set(P.node_sections(name)), (name, declared)
    finally:
        for proc in procs.values():
            stop(proc)
    rec = RecorderNode(cli_args=["--ros-args", "--params-file", str(PAPER), "-p",
                                 "dynamics.mass:=5.0", "-p", f"output:={tmp_path / 'bag2'}"],
                       use_global_arguments=False)
    try:
        recorded = rec.run_params()
        assert recorded.dynamics.mass == 5.0
        assert recorded.supervisor == P.load_file(PAPER).supervisor
        with pytest.raises(AttributeError, match="recorder_node does not declare geometry"):
            rec.params.geometry.l1_left  # noqa: B018 - the guard is under test
    finally:
        rec.destroy_node()
