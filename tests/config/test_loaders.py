"""Loading the peer's parameter files: its real configs, and small fixtures for each branch."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from roboloc.config import FilterConfig, load_filter_config
from roboloc.errors import ConfigError
from roboloc.frames import Transform

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data"
CONFIGS = DATA / "robot_localization" / "config"

VX_VY_VZ = (False,) * 6 + (True,) * 3 + (False,) * 6
BAG1_IMU = (False,) * 3 + (True,) * 3 + (False,) * 3 + (True, True, False) + (True,) * 3
BAG2_ODOM = (False,) * 6 + (True,) * 3 + (False, False, True) + (False,) * 3
BAG2_IMU = (False,) * 3 + (True,) * 3 + (False,) * 3 + (True,) * 6
BAG1_Q = [0.05, 0.05, 0.06, 0.03, 0.03, 0.06, 0.025, 0.025, 0.04]
BAG1_Q += [0.01, 0.01, 0.02, 0.01, 0.01, 0.015]
BAG2_Q_TAIL = [0.03, 0.03, 0.06, 0.025, 0.025, 0.05, 0.002, 0.002, 0.004, 0.01, 0.01, 0.01]


def peer_file(name: str) -> Path:
    path = CONFIGS / name
    if not path.is_file():
        pytest.skip(f"the peer's configs are not available ({path} is missing)")
    return path


def write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


# -- the peer's real files --------------------------------------------------------------------


HUSKY, JACKAL = "/husky_velocity_controller/odom", "/jackal_velocity_controller/odom"


@pytest.mark.integration
@pytest.mark.parametrize(
    ("name", "filter_type", "frequency", "odom_topic", "transforms"),
    [
        ("noetic_test_ekf_localization_node_bag1.test", "ekf", 30.0, HUSKY, 1),
        ("noetic_test_ekf_localization_node_bag2.test", "ekf", 50.0, JACKAL, 0),
        ("noetic_test_ukf_localization_node_bag1.test", "ukf", 30.0, HUSKY, 1),
        ("noetic_test_ukf_localization_node_bag2.test", "ukf", 50.0, JACKAL, 0),
        ("ros2_test_ekf_localization_node_bag1.yaml", "ekf", 30.0, HUSKY, 0),
        ("ros2_test_ekf_localization_node_bag2.yaml", "ekf", 50.0, JACKAL, 0),
        ("ros2_test_ukf_localization_node_bag1.yaml", "ukf", 30.0, HUSKY, 0),
        ("ros2_test_ukf_localization_node_bag2.yaml", "ukf", 50.0, JACKAL, 0),
    ],
)
def test_peer_test_configs(
    name: str, filter_type: str, frequency: float, odom_topic: str, transforms: int
) -> None:
    config = load_filter_config(peer_file(name))
    bag = "bag1" if "bag1" in name else "bag2"
    assert config.node_name == f"test_{filter_type}_localization_node_{bag}_{filter_type}"
    assert config.source == str(CONFIGS / name)
    assert config.filter_type == filter_type
    assert config.frequency == frequency
    assert config.sensor_timeout == 0.1
    assert config.world_frame == "odom" and config.base_link_frame == "base_link"
    assert [s.name for s in config.sensors] == ["odom0", "imu0"]
    odom0, imu0 = config.sensors
    assert odom0.topic == odom_topic and imu0.topic == "/imu/data"
    assert odom0.update_vector == (VX_VY_VZ if bag == "bag1" else BAG2_ODOM)
    assert imu0.update_vector == (BAG1_IMU if bag == "bag1" else BAG2_IMU)
    assert imu0.remove_gravitational_acceleration and not odom0.differential
    assert odom0.queue_size == 10 and imu0.queue_size == 10
    assert len(config.static_transforms) == transforms
    q = np.diag(config.process_noise_covariance)
    if bag == "bag1":
        np.testing.assert_array_equal(q, BAG1_Q)
    else:
        np.testing.assert_array_equal(q[:2], [0.03, 0.03])
        assert q[2] == (0.4 if name.startswith("noetic") else 0.04)
        np.testing.assert_array_equal(q[3:], BAG2_Q_TAIL)
    np.testing.assert_array_equal(config.initial_estimate_covariance, 1e-9 * np.eye(15))
    assert (config.alpha, config.kappa, config.beta) == (0.001, 0.0, 2.0)


@pytest.mark.integration
def test_bag1_static_transform_and_live_only_keys() -> None:
    config = load_filter_config(peer_file("noetic_test_ekf_localization_node_bag1.test"))
    (spec,) = config.static_transforms
    assert (spec.parent, spec.child) == ("base_link", "imu_link")
    np.testing.assert_allclose(spec.transform.translation, [0.0, -0.3, 0.52])
    expected = Transform.from_xyz_rpy(0.0, -0.3, 0.52, 1.570796327, 0.0, -1.570796327)
    np.testing.assert_allclose(spec.transform.rotation, expected.rotation, atol=1e-12)
    assert config.live_only["print_diagnostics"] is True
    assert config.live_only["debug_out_file"] == "debug_ekf_localization.txt"


@pytest.mark.integration
def test_ros2_file_picks_the_filter_not_the_checker() -> None:
    path = peer_file("ros2_test_ekf_localization_node_bag1.yaml")
    config = load_filter_config(path, node="test_ekf_localization_node_bag1_ekf")
    assert config.live_only["use_sim_time"] is True
    with pytest.raises(
        ConfigError,
        match=r"Unknown parameter 'final_x' in .*\(node test_ekf_localization_node_bag1_pose\)",
    ):
        load_filter_config(path, node="test_ekf_localization_node_bag1_pose")


@pytest.mark.integration
@pytest.mark.parametrize("name", ["ekf_template.yaml", "ukf_template.yaml"])
def test_templates_with_and_without_use_control(name: str, tmp_path: Path) -> None:
    path = peer_file(name)
    controlled = load_filter_config(path)
    control = controlled.control
    assert control is not None and not controlled.inactive
    assert control.axes == (True, False, False, False, False, True)
    assert control.timeout == 0.2 and not control.stamped
    assert control.acceleration_limits == (1.3, 0.0, 0.0, 0.0, 0.0, 3.4)
    assert control.deceleration_limits == (1.3, 0.0, 0.0, 0.0, 0.0, 4.5)
    assert control.acceleration_gains == (0.8, 0.0, 0.0, 0.0, 0.0, 0.9)
    assert control.deceleration_gains == (1.0, 0.0, 0.0, 0.0, 0.0, 1.0)
    text = path.read_text(encoding="utf-8")
    assert "\nuse_control: true\n" in text
    copy = write(tmp_path, name, text.replace("\nuse_control: true\n", "\nuse_control: false\n"))
    config = load_filter_config(copy)
    assert config.control is None
    assert config.node_name == "" and config.filter_type == "ekf"  # a flat file cannot tell
    assert [s.name for s in config.sensors] == ["odom0", "odom1", "imu0", "pose0", "twist0"]
    assert config.sensor("odom0").pose_rejection_threshold == 5.0
    assert config.sensor("odom1").relative and config.sensor("odom1").queue_size == 2
    assert config.sensor("pose0").pose_rejection_threshold == 2.0
    assert config.sensor("pose0").differential
    assert config.sensor("twist0").twist_rejection_threshold == 2.0
    assert config.sensor("imu0").linear_acceleration_rejection_threshold == 0.8
    assert config.inactive["control_config"] == (True, False, False, False, False, True)
    assert config.live_only["debug_out_file"] == "/path/to/debug/file.txt"
    np.testing.assert_array_equal(np.diag(config.process_noise_covariance), BAG1_Q)


@pytest.mark.integration
def test_dual_ekf_example_needs_a_node() -> None:
    path = peer_file("dual_ekf_navsat_example.yaml")
    with pytest.raises(
        ConfigError,
        match=r"several state-estimation nodes \(ekf_se_odom, ekf_se_map\); pass node=",
    ):
        load_filter_config(path)
    odom = load_filter_config(path, node="ekf_se_odom")
    assert odom.node_name == "ekf_se_odom" and odom.world_frame == "odom"
    assert [s.name for s in odom.sensors] == ["odom0", "imu0"]
    assert odom.sensor("odom0").nodelay
    assert odom.process_noise_covariance[0, 0] == 1e-3  # written "1e-3" in the file
    map_ = load_filter_config(path, node="ekf_se_map")
    assert map_.world_frame == "map"
    assert [s.name for s in map_.sensors] == ["odom0", "odom1", "imu0"]
    assert map_.sensor("odom1").topic == "odometry/gps"
    assert map_.initial_estimate_covariance[2, 2] == 1e-9
    with pytest.raises(
        ConfigError, match=r"has no state-estimation node 'ekf' \(nodes: ekf_se_odom, ekf_se_map"
    ):
        load_filter_config(path, node="ekf")
    with pytest.raises(ConfigError, match="Unknown parameter 'delay'"):
        load_filter_config(path, node="navsat_transform")


@pytest.mark.integration
def test_navsat_template_is_not_a_filter() -> None:
    with pytest.raises(ConfigError, match="holds navsat_transform_node parameters"):
        load_filter_config(peer_file("navsat_transform_template.yaml"))


# -- YAML fixtures ----------------------------------------------------------------------------

ROS2_TWO_NODES = """\
robot:
  ekf_local:
    ros__parameters:
      odom0: wheel/odom
      frequency: 20.0
  ekf_global:
    ros__parameters:
      odom0: wheel/odom
      world_frame: map
/**:
  ros__parameters:
    use_sim_time: true
"""


def test_ros2_namespaces_and_wildcards(tmp_path: Path) -> None:
    path = write(tmp_path, "two.yaml", ROS2_TWO_NODES)
    with pytest.raises(ConfigError, match=r"robot/ekf_local, robot/ekf_global\); pass node="):
        load_filter_config(path)
    local = load_filter_config(path, node="ekf_local")
    assert local.node_name == "robot/ekf_local" and local.frequency == 20.0
    assert local.live_only["use_sim_time"] is True  # from /**
    assert load_filter_config(path, node="/robot/ekf_global").world_frame == "map"


def test_ros2_wildcard_only_and_nested_params(tmp_path: Path) -> None:
    text = "/**:\n  ros__parameters:\n    imu0: imu\n    diagnostic_updater:\n      period: 2.0\n"
    config = load_filter_config(write(tmp_path, "w.yaml", text))
    assert config.sensors[0].topic == "imu"
    assert config.live_only["diagnostic_updater.period"] == 2.0


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("ekf:\n  ros__parameters: [1, 2]\n", r"the ros__parameters of 'ekf' must be a mapping"),
        ("ekf:\n  ros__parameters: {}\nfrequency: 3\n", r"'frequency' must be a node or names"),
        ("- 1\n- 2\n", r"must hold a mapping of parameter \(or node\) names. Got list"),
        ("", r"is empty; it holds no parameters"),
        ("a:\n  odom0: x\nb:\n  world_frame: odom\n", r"several state-estimation nodes \(a, b\)"),
        ("a:\n  x: 1\nb:\n  y: 2\n", r"holds no state-estimation \(ekf/ukf\) node \(nodes: a, b\)"),
    ],
)
def test_yaml_structure_errors(tmp_path: Path, text: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        load_filter_config(write(tmp_path, "bad.yaml", text))


def test_ros1_namespaced_nodes(tmp_path: Path) -> None:
    text = "robot:\n  ekf:\n    odom0: o\n  navsat:\n    datum: [1, 2, 3]\n    frequency: 3\n"
    config = load_filter_config(write(tmp_path, "ns.yaml", text))
    assert config.node_name == "robot/ekf"


def test_flat_file_refuses_a_node(tmp_path: Path) -> None:
    path = write(tmp_path, "flat.yaml", "odom0: o\nfrequency: 10\n")
    assert load_filter_config(path).frequency == 10.0
    with pytest.raises(ConfigError, match=r"single node without node names; node='ekf' cannot"):
        load_filter_config(path, node="ekf")


def test_misspelled_key_names_file_and_suggestion(tmp_path: Path) -> None:
    path = write(tmp_path, "typo.yaml", "ekf:\n  odom0: o\n  odom0_mahal_threshold: 3\n")
    with pytest.raises(
        ConfigError,
        match=r"Unknown parameter 'odom0_mahal_threshold' in .*typo\.yaml \(node ekf\)\. "
        r"Did you mean 'odom0_pose_rejection_threshold'\?",
    ):
        load_filter_config(path)


def test_yaml_syntax_error_names_file_and_line(tmp_path: Path) -> None:
    path = write(tmp_path, "broken.yaml", "frequency: 30\nodom0: [a, b\nimu0: x\n")
    with pytest.raises(ConfigError, match=r"broken\.yaml is not valid YAML: .* at line \d+"):
        load_filter_config(path)


def test_missing_file_and_directory(tmp_path: Path) -> None:
    with pytest.raises(
        ConfigError, match=r"Cannot read the parameter file '.*nope\.yaml': no such"
    ):
        load_filter_config(tmp_path / "nope.yaml")
    with pytest.raises(ConfigError, match=r"Cannot read the launch file '.*nope\.launch': no such"):
        load_filter_config(tmp_path / "nope.launch")
    (tmp_path / "dir.yaml").mkdir()
    with pytest.raises(ConfigError, match="it is a directory"):
        load_filter_config(tmp_path / "dir.yaml")


# -- launch XML fixtures ----------------------------------------------------------------------

LAUNCH = """\
<launch>
  <arg name="rate" default="25"/>
  <arg name="use_tf" value="true"/>
  <param name="/use_sim_time" value="true"/>
  <param name="robot_description" command="$(find xacro)/xacro robot.urdf"/>
  <node pkg="tf" type="static_transform_publisher" name="bl_gps"
        args="1 0 0.5 0 0 0 1 base_link gps 100"/>
  <group ns="robot">
    <node pkg="robot_localization" type="ukf_node" name="ukf" clear_params="true">
      <param name="frequency" value="$(arg rate)"/>
      <param name="odom0" value="wheel/odom"/>
      <param name="~two_d_mode" value="TRUE"/>
      <param name="publish_tf" value="$(arg use_tf)" type="bool"/>
      <param name="odom0_queue_size" value="5" type="int"/>
      <param name="sensor_timeout" value="1" type="double"/>
      <param name="base_link_frame" value="10" type="str"/>
      <param name="print_diagnostics" value="true" if="false"/>
      <rosparam param="odom0_config">[false, false, false, false, false, false,
                                      true, true, true, false, false, false,
                                      false, false, false]</rosparam>
      <rosparam>
        imu0: imu/data
        imu0_remove_gravitational_acceleration: true
      </rosparam>
      <rosparam command="load" file="more.yaml"/>
    </node>
  </group>
  <node pkg="rosbag" type="play" name="play" args="$(find robot_localization)/test.bag"/>
  <test test-name="check" pkg="robot_localization" type="checker">
    <param name="final_x" value="$(arg undefined)"/>
  </test>
</launch>
"""


def test_launch_file_features(tmp_path: Path) -> None:
    write(tmp_path, "more.yaml", "imu0_config: [false, false, false, true, true, true,\n"
          "  false, false, false, true, true, true, true, true, true]\nkappa: 1e-1\n")  # fmt: skip
    config = load_filter_config(write(tmp_path, "robot.launch", LAUNCH))
    assert isinstance(config, FilterConfig)
    assert config.node_name == "robot/ukf" and config.filter_type == "ukf"
    assert config.frequency == 25.0 and config.sensor_timeout == 1.0
    assert config.two_d_mode and config.publish_tf
    assert config.base_link_frame == "10"
    assert "print_diagnostics" not in config.live_only  # if="false"
    assert "use_sim_time" not in config.live_only  # a global parameter
    odom0, imu0 = config.sensors
    assert odom0.update_vector == VX_VY_VZ and odom0.queue_size == 5
    assert imu0.topic == "imu/data" and imu0.remove_gravitational_acceleration
    assert imu0.update_vector == BAG2_IMU
    assert config.kappa == 0.1
    (spec,) = config.static_transforms
    assert (spec.parent, spec.child) == ("base_link", "gps")
    np.testing.assert_allclose(spec.transform.translation, [1.0, 0.0, 0.5])
    assert spec.transform.is_identity() is False and math.isclose(spec.transform.rotation[0, 0], 1)


def node_launch(body: str, *, outside: str = "", node_type: str = "ekf_localization_node") -> str:
    return (
        f'<launch>{outside}<node pkg="robot_localization" type="{node_type}" name="ekf">'
        f'<param name="odom0" value="o"/>{body}</node></launch>'
    )


def test_global_rosparam_reaches_the_node(tmp_path: Path) -> None:
    outside = '<rosparam ns="ekf">frequency: 12</rosparam><rosparam>other: {x: 1}</rosparam>'
    config = load_filter_config(write(tmp_path, "g.launch", node_launch("", outside=outside)))
    assert config.frequency == 12.0


def test_launch_picks_by_node_and_sniffs_content(tmp_path: Path) -> None:
    text = (
        '<launch><node pkg="robot_localization" type="ekf_node" name="a"><param name="odom0" '
        'value="x"/></node><node pkg="robot_localization" type="ekf_node" name="b"/>'
        '<node pkg="rosbag" type="play" name="play"/></launch>'
    )
    path = write(tmp_path, "two_filters", text)  # no extension: recognised as XML
    with pytest.raises(ConfigError, match=r"several state-estimation nodes \(a, b\)"):
        load_filter_config(path)
    assert load_filter_config(path, node="a").sensors[0].topic == "x"
    assert load_filter_config(path, node="b").sensors == ()
    with pytest.raises(ConfigError, match=r"'play' is rosbag/play, not a robot_localization"):
        load_filter_config(path, node="play")
    with pytest.raises(
        ConfigError, match=r"has no state-estimation node 'c' \(nodes: a, b, play\)"
    ):
        load_filter_config(path, node="c")


@pytest.mark.parametrize(
    ("body", "outside", "message"),
    [
        (
            '<rosparam command="load" file="$(find my_robot)/config/ekf.yaml"/>',
            "",
            r"uses \$\(find my_robot\), which roboloc cannot resolve",
        ),
        ('<param name="frequency" value="$(arg rate)"/>', "", r"uses \$\(arg rate\), but no <arg"),
        (
            '<param name="frequency" value="$(arg rate)"/>',
            '<arg name="rate"/>',
            r"uses \$\(arg rate\), which has no default or value",
        ),
        ('<param name="frequency" value="$(eval 1+2)"/>', "", r"does not support"),
        ('<param name="frequency" value="x" type="int"/>', "", r'type="int" but the value \'x\''),
        ('<param name="frequency" value="1" type="float"/>', "", r'unknown type="float"'),
        ('<param name="frequency" value="yes" type="bool"/>', "", r'type="bool" but the value'),
        ('<param name="frequency"/>', "", r"has no 'value' attribute"),
        ('<param value="3"/>', "", r"a <param> element has no 'name' attribute"),
        ('<param name="frequency" command="echo 3"/>', "", r"runs a command"),
        ('<rosparam command="delete" param="frequency"/>', "", r'command="delete" is not sup'),
        ("<rosparam>[1, 2]</rosparam>", "", r"without param= must hold a mapping"),
        ("<rosparam>a: [1, 2</rosparam>", "", r"the YAML text of <rosparam> is not valid YAML"),
        ('<rosparam command="load" file="missing.yaml"/>', "", r"Cannot read .*missing\.yaml"),
        ('<param name="frequency" value="-2"/>', "", r"'frequency' parameter must be greater"),
        ('<param name="frequency" value="3" if="maybe"/>', "", r"if= attribute .* true or false"),
        ("", '<include file="other.launch"/>', r'<include file="other.launch"> is not supported'),
        (
            "",
            '<node pkg="tf2_ros" type="static_transform_publisher" name="bad" args="0 0 base"/>',
            r"the static_transform_publisher node 'bad': A static transform must be",
        ),
    ],
)
def test_launch_errors(tmp_path: Path, body: str, outside: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        load_filter_config(write(tmp_path, "bad.launch", node_launch(body, outside=outside)))


def test_launch_filter_type_from_node_type(tmp_path: Path) -> None:
    text = node_launch('<param name="filter_type" value="ekf"/>', node_type="ukf_node")
    with pytest.raises(ConfigError, match="'filter_type' parameter is 'ekf' but the node runs"):
        load_filter_config(write(tmp_path, "t.launch", text))


def test_launch_without_filter_and_wrong_root(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"holds no state-estimation \(ekf/ukf\) node"):
        load_filter_config(write(tmp_path, "a.launch", "<launch><!-- empty --></launch>"))
    with pytest.raises(ConfigError, match=r"the root element must be <launch>. Got <robot>"):
        load_filter_config(write(tmp_path, "b.xml", "<robot/>"))


def test_xml_syntax_error(tmp_path: Path) -> None:
    path = write(tmp_path, "broken.test", "<launch>\n  <node pkg='x'>\n</launch>\n")
    with pytest.raises(ConfigError, match=r"broken\.test is not valid XML: mismatched tag: line 3"):
        load_filter_config(path)


def test_launch_environment_substitutions(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ROBOLOC_TEST_TOPIC", "env/odom")
    monkeypatch.delenv("ROBOLOC_TEST_UNSET", raising=False)
    write(tmp_path, "frame.txt", "chassis")
    body = (
        '<param name="odom1" value="$(env ROBOLOC_TEST_TOPIC)"/>'
        '<param name="imu0" value="$(optenv ROBOLOC_TEST_UNSET imu/fallback)"/>'
        '<param name="pose0" value="$(anon pose)"/>'
        '<param name="debug_out_file" value="$(dirname)/debug.txt"/>'
        '<param name="base_link_frame" textfile="frame.txt"/>'
    )
    config = load_filter_config(write(tmp_path, "env.launch", node_launch(body)))
    assert config.sensor("odom1").topic == "env/odom"
    assert config.sensor("imu0").topic == "imu/fallback"
    assert config.sensor("pose0").topic == "pose"
    assert config.live_only["debug_out_file"] == f"{tmp_path.resolve()}/debug.txt"
    assert config.base_link_frame == "chassis"
    unset = node_launch('<param name="imu0" value="$(env ROBOLOC_TEST_UNSET)"/>')
    with pytest.raises(ConfigError, match=r"uses \$\(env ROBOLOC_TEST_UNSET\), which is not set"):
        load_filter_config(write(tmp_path, "unset.launch", unset))


def test_file_that_is_not_utf8(tmp_path: Path) -> None:
    path = tmp_path / "latin1.yaml"
    path.write_bytes(b"odom0: caf\xe9\n")
    with pytest.raises(ConfigError, match="it is not UTF-8 text"):
        load_filter_config(path)
