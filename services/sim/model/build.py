"""Build the NAO H25 V5 MJCF (and the URDF the walk engine's IK uses) from the facts.

Source: ``services/sim/data/nao/nao_h25_v5.json`` — kinematic and inertial data
parsed from ros-naoqi/nao_robot (nao_description, naoV50 generated URDF, BSD
licence), generated from Aldebaran's published NAO H25 V5 data. Collision and
visual geometry are primitives chosen here (no meshes).

    python -m teleolearn.sim.model.build      # rewrites nao.xml, scene.xml, nao.urdf

The generated files are committed; this script is how they were made. The
standing keyframe comes from the walk engine's initial pose (``stand_pose``
below, written by ``teleolearn.sim.walk.stance``).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

HERE = Path(__file__).parent
FACTS = HERE.parent / "data" / "nao" / "nao_h25_v5.json"

LEG = ("HipYawPitch", "HipRoll", "HipPitch", "KneePitch", "AnklePitch", "AnkleRoll")
KP_LEG = float(__import__("os").environ.get("NAO_KP_LEG", 200))
DAMP_LEG = float(__import__("os").environ.get("NAO_DAMP_LEG", 1))
MIN_MASS = 0.001  # the 2 g grippers are 2e-6 kg in the source: too light for a stable step

# Sole box (m): 0.16 long, 0.088 wide, 0.01 thick, underside at the sole frame,
# centred 0.02 m forward of it (the middle of the FSRs).
SOLE_HALF = (0.08, 0.044, 0.005)
SOLE_X = 0.02
FSR_HALF = (0.035, 0.025, 0.008)  # each FSR reads its quarter of the sole

# Primitive geometry per link: (kind, params) in the link frame.
GEOMS = {
    "torso": [("box", dict(pos=(-0.008, 0, 0.025), size=(0.045, 0.055, 0.075)))],
    "Head": [("sphere", dict(pos=(-0.005, 0, 0.055), size=(0.062,)))],
    "Neck": [],
    "LThigh": [("capsule", dict(fromto=(0, 0, -0.01, 0, 0, -0.09), size=(0.03,)))],
    "RThigh": [("capsule", dict(fromto=(0, 0, -0.01, 0, 0, -0.09), size=(0.03,)))],
    "LTibia": [("capsule", dict(fromto=(0, 0, -0.01, 0, 0, -0.085), size=(0.027,)))],
    "RTibia": [("capsule", dict(fromto=(0, 0, -0.01, 0, 0, -0.085), size=(0.027,)))],
    "LBicep": [("capsule", dict(fromto=(0.01, 0, 0, 0.09, 0.01, 0), size=(0.025,)))],
    "RBicep": [("capsule", dict(fromto=(0.01, 0, 0, 0.09, -0.01, 0), size=(0.025,)))],
    "LForeArm": [("capsule", dict(fromto=(0.0, 0, 0, 0.05, 0, 0), size=(0.022,)))],
    "RForeArm": [("capsule", dict(fromto=(0.0, 0, 0, 0.05, 0, 0), size=(0.022,)))],
    "l_wrist": [("capsule", dict(fromto=(0.01, 0, 0, 0.06, 0, -0.01), size=(0.02,)))],
    "r_wrist": [("capsule", dict(fromto=(0.01, 0, 0, 0.06, 0, -0.01), size=(0.02,)))],
}


def fmt(v) -> str:
    return " ".join(f"{x:.6g}" for x in v)


def load_facts() -> dict:
    return json.loads(FACTS.read_text())


def children(facts: dict) -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {}
    for j in facts["joints"]:
        out.setdefault(j["parent"], []).append(j)
    return out


def frames_of(facts: dict, link: str) -> list[dict]:
    return [f for f in facts["frames"] if f["parent"] == link]


def joint_class(name: str) -> str:
    if any(name.endswith(p) for p in LEG):
        return "leg"
    if name.endswith("Hand"):
        return "hand"
    return "arm"  # arms and head


def rpy_to_quat(r: float, p: float, y: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = (math.cos(r / 2), math.sin(r / 2), math.cos(p / 2), math.sin(p / 2),
                              math.cos(y / 2), math.sin(y / 2))
    return np.array([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy])


def inertial_xml(link: dict) -> str:
    i = link["inertia"]
    m = max(link["mass"], MIN_MASS)
    scale = m / link["mass"]
    full = [i["ixx"] * scale, i["iyy"] * scale, i["izz"] * scale, i["ixy"] * scale, i["ixz"] * scale, i["iyz"] * scale]
    full = [max(v, 1e-8) if k < 3 else v for k, v in enumerate(full)]
    return f'<inertial pos="{fmt(link["com"])}" mass="{m:.6g}" fullinertia="{fmt(full)}"/>'


# ---------------------------------------------------------------- MJCF

def sole_xml(side: str, sole: dict, ind: str) -> list[str]:
    z = sole["xyz"][2]
    p = "l" if side == "L" else "r"
    lines = [
        f'{ind}<site name="{p}_sole" class="frame" pos="{fmt(sole["xyz"])}"/>',
        f'{ind}<geom name="{p}_sole" class="sole" pos="{SOLE_X} 0 {z + SOLE_HALF[2]:.6g}" size="{fmt(SOLE_HALF)}"/>',
        f'{ind}<geom name="{p}_foot_visual" class="visual" type="box" pos="{SOLE_X - 0.005} 0 {z + 0.02:.6g}" size="0.07 0.04 0.012"/>',
    ]
    return lines


def body_xml(facts, kids, link_name, joint, depth, out):
    ind = "  " * depth
    link = facts["links"][link_name]
    pos = joint["xyz"] if joint else (0, 0, 0)
    out.append(f'{ind}<body name="{link_name}" pos="{fmt(pos)}">' if joint else
               f'{ind}<body name="{link_name}" pos="0 0 0.33" childclass="nao">')
    ind2 = ind + "  "
    if joint is None:
        out.append(f'{ind2}<freejoint name="root"/>')
    out.append(f"{ind2}{inertial_xml(link)}")
    if joint is not None:
        out.append(f'{ind2}<joint name="{joint["name"]}" class="{joint_class(joint["name"])}" axis="{fmt(joint["axis"])}" '
                   f'range="{joint["lower"]:.6g} {joint["upper"]:.6g}"/>')
    for kind, g in GEOMS.get(link_name, []):
        attrs = " ".join(f'{k}="{fmt(v)}"' for k, v in g.items())
        out.append(f'{ind2}<geom name="{link_name}_geom" type="{kind}" {attrs}/>')
    for f in frames_of(facts, link_name):
        n = f["name"].removesuffix("_frame")
        if n in ("l_sole", "r_sole"):
            out.extend(sole_xml("L" if n == "l_sole" else "R", f, ind2))
        elif "Fsr" in n:
            out.append(f'{ind2}<site name="{n}" class="fsr" pos="{fmt(f["xyz"])}"/>')
        elif n.startswith("Camera"):
            q = rpy_to_quat(*f["rpy"])
            out.append(f'{ind2}<site name="{n}" class="frame" pos="{fmt(f["xyz"])}" quat="{fmt(q)}"/>')
            # a MuJoCo camera looks along its -z with +y up; the NAO camera looks along +x
            pitch = f["rpy"][1]
            up = np.array([math.sin(pitch), 0, math.cos(pitch)])
            xax = np.array([0, -1, 0])  # camera right = robot's -y
            cam = "head_camera" if n == "CameraTop" else "head_camera_bottom"
            out.append(f'{ind2}<camera name="{cam}" pos="{fmt(f["xyz"])}" xyaxes="{fmt(xax)} {fmt(up)}" fovy="47.6"/>')
        elif n.startswith("ImuTorso"):
            out.append(f'{ind2}<site name="{n}" class="frame" pos="{fmt(f["xyz"])}"/>')
        else:
            q = rpy_to_quat(*f["rpy"])
            out.append(f'{ind2}<site name="{n}" class="frame" pos="{fmt(f["xyz"])}" quat="{fmt(q)}"/>')
    for j in kids.get(link_name, []):
        body_xml(facts, kids, j["child"], j, depth + 1, out)
    out.append(f"{ind}</body>")


def build_mjcf(facts: dict, stand_pose: dict) -> str:
    stand = stand_pose["joints"]
    kids = children(facts)
    joints = facts["joints"]
    out = [
        "<!-- NAO H25 V5, generated by services/sim/model/build.py from services/sim/data/nao/nao_h25_v5.json.",
        "     Kinematics and inertia: ros-naoqi/nao_robot nao_description (naoV50 generated URDF), BSD licence,",
        "     from Aldebaran's published NAO H25 V5 data. Geometry: primitives (no meshes), this project (MIT).",
        "     Conventions follow MuJoCo Menagerie: robot here with default classes, scene.xml adds floor, light, ball. -->",
        '<mujoco model="nao_h25_v5">',
        '  <compiler angle="radian" autolimits="true"/>',
        # one robot is one island: MuJoCo's island discovery is pure overhead here (6 % of a walking step); without
        # it walks, shoves and get-ups came out identical to the bit (checked 2026-12-25, sim README)
        '  <option integrator="implicitfast" timestep="0.0025"><flag island="disable"/></option>',
        "  <default>",
        '    <default class="nao">',
        '      <joint damping="0.2" armature="0.005" frictionloss="0.0"/>',
        '      <geom contype="2" conaffinity="1" condim="3" friction="1.0 0.005 0.0001" rgba="0.92 0.92 0.9 1" group="2"/>',
        '      <site group="4" rgba="1 0 0 0.5"/>',
        f'      <default class="leg"><joint/><position kp="{KP_LEG}" dampratio="{DAMP_LEG}"/></default>',
        '      <default class="arm"><joint/><position kp="20"/></default>',
        '      <default class="hand"><joint/><position kp="2"/></default>',
        '      <default class="sole"><geom type="box" condim="4" priority="1" friction="1.0 0.1 0.0001" rgba="0.3 0.3 0.35 1" group="3"/></default>',
        '      <default class="visual"><geom contype="0" conaffinity="0" group="1" rgba="0.4 0.45 0.55 1"/></default>',
        '      <default class="frame"><site size="0.005"/></default>',
        f'      <default class="fsr"><site type="box" size="{fmt(FSR_HALF)}" rgba="0 0.6 1 0.3"/></default>',
        "    </default>",
        "  </default>",
        "  <worldbody>",
    ]
    body_xml(facts, kids, facts["root_link"], None, 2, out)
    out.append("  </worldbody>")
    out.append("  <equality>")
    out.append('    <!-- one motor drives both hip yaw-pitch joints on the real robot -->')
    out.append('    <joint name="HipYawPitch_coupling" joint1="RHipYawPitch" joint2="LHipYawPitch" polycoef="0 1 0 0 0" solref="0.005 1"/>')
    out.append("  </equality>")
    out.append("  <actuator>")
    for j in joints:
        if j.get("coupled_to"):
            continue
        out.append(f'    <position name="{j["name"]}" joint="{j["name"]}" class="{joint_class(j["name"])}" '
                   f'ctrlrange="{j["lower"]:.6g} {j["upper"]:.6g}" forcerange="{-j["effort_Nm"]:.6g} {j["effort_Nm"]:.6g}"/>')
    out.append("  </actuator>")
    out.append("  <sensor>")
    out.append('    <gyro name="gyro" site="ImuTorsoGyrometer"/>')
    out.append('    <accelerometer name="accelerometer" site="ImuTorsoAccelerometer"/>')
    out.append('    <framequat name="torso_quat" objtype="site" objname="ImuTorsoGyrometer"/>')
    for side in ("L", "R"):
        for c in ("FL", "FR", "RL", "RR"):
            out.append(f'    <touch name="{side}Fsr{c}" site="{side}Fsr{c}"/>')
    for j in joints:
        out.append(f'    <jointpos name="{j["name"]}_pos" joint="{j["name"]}"/>')
    out.append("  </sensor>")
    # keyframe: the walk engine's stand (arms down at the sides)
    qpos = list(stand_pose["torso_pos"]) + list(stand_pose["torso_quat"]) + [stand.get(j["name"], 0.0) for j in joints]
    ctrl = [stand.get(j["name"], 0.0) for j in joints if not j.get("coupled_to")]
    out.append("  <keyframe>")
    out.append(f'    <key name="stand" qpos="{fmt(qpos)}" ctrl="{fmt(ctrl)}"/>')
    out.append("  </keyframe>")
    out.append("</mujoco>")
    return "\n".join(out) + "\n"


SCENE = """<!-- The task's world: floor, light, the orange ball (a marker of the target: it does not collide). -->
<mujoco model="nao_scene">
  <include file="nao.xml"/>
  <statistic center="0 0 0.25" extent="1.2"/>
  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="140" elevation="-25" offwidth="1280" offheight="960"/>
    <quality shadowsize="2048"/>
  </visual>
  <asset>
    <texture type="skybox" builtin="gradient" rgb1="0.35 0.5 0.7" rgb2="0 0 0" width="512" height="3072"/>
    <texture type="2d" name="groundplane" builtin="checker" mark="edge" rgb1="0.22 0.32 0.38" rgb2="0.12 0.2 0.26"
             markrgb="0.8 0.8 0.8" width="300" height="300"/>
    <material name="groundplane" texture="groundplane" texuniform="true" texrepeat="2 2" reflectance="0.1"/>
    <material name="ball" rgba="1 0.45 0 1"/>
  </asset>
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="floor" size="0 0 0.05" type="plane" material="groundplane" contype="1" conaffinity="2" friction="1.0 0.005 0.0001"/>
    <body name="ball" mocap="true" pos="1 0 0.05">
      <geom name="ball" type="sphere" size="0.05" material="ball" contype="0" conaffinity="0"/>
    </body>
    <camera name="top" pos="0 0 4" xyaxes="1 0 0 0 1 0" fovy="60" mode="fixed"/>
    <camera name="follow" pos="0.9 -0.9 0.6" xyaxes="0.707 0.707 0 -0.3 0.3 0.9" mode="trackcom" target="torso"/>
  </worldbody>
</mujoco>
"""


# ---------------------------------------------------------------- URDF for the IK (placo / pinocchio)

def build_urdf(facts: dict) -> str:
    out = ['<?xml version="1.0"?>',
           "<!-- generated by services/sim/model/build.py from nao_h25_v5.json (BSD source, see nao.xml); for the walk IK -->",
           '<robot name="nao">']
    for name, link in facts["links"].items():
        i = link["inertia"]
        m = max(link["mass"], MIN_MASS)
        s = m / link["mass"]
        out.append(f'  <link name="{name}"><inertial><origin xyz="{fmt(link["com"])}" rpy="0 0 0"/><mass value="{m:.6g}"/>'
                   f'<inertia ixx="{i["ixx"] * s:.6g}" ixy="{i["ixy"] * s:.6g}" ixz="{i["ixz"] * s:.6g}" '
                   f'iyy="{i["iyy"] * s:.6g}" iyz="{i["iyz"] * s:.6g}" izz="{i["izz"] * s:.6g}"/></inertial></link>')
    for j in facts["joints"]:
        out.append(f'  <joint name="{j["name"]}" type="revolute"><parent link="{j["parent"]}"/><child link="{j["child"]}"/>'
                   f'<origin xyz="{fmt(j["xyz"])}" rpy="0 0 0"/><axis xyz="{fmt(j["axis"])}"/>'
                   f'<limit lower="{j["lower"]}" upper="{j["upper"]}" effort="{j["effort_Nm"]}" velocity="{j["velocity_rad_s"]}"/></joint>')
    # the frames the walk engine needs: trunk, left_foot, right_foot (soles)
    # (and left_hip_yaw, head_base, head_pitch, camera, which placo's HumanoidRobot measures)
    extra = {"trunk": ("torso", (0, 0, 0)), "left_hip_yaw": ("LPelvis", (0, 0, 0)),
             "head_base": ("Neck", (0, 0, 0)), "head_pitch": ("Head", (0, 0, 0))}
    for f in facts["frames"]:
        if f["name"] == "CameraTop_frame":
            extra["camera"] = (f["parent"], f["xyz"])
        if f["name"] == "l_sole":
            extra["left_foot"] = (f["parent"], f["xyz"])
        if f["name"] == "r_sole":
            extra["right_foot"] = (f["parent"], f["xyz"])
    for name, (parent, xyz) in extra.items():
        out.append(f'  <link name="{name}"/>')
        out.append(f'  <joint name="{name}_fixed" type="fixed"><parent link="{parent}"/><child link="{name}"/>'
                   f'<origin xyz="{fmt(xyz)}" rpy="0 0 0"/></joint>')
    out.append("</robot>")
    return "\n".join(out) + "\n"


STAND_FILE = HERE / "stand.json"
SOLE_CLEARANCE = 0.0003  # the keyframe puts the soles this far above the floor


def compute_stand() -> dict:
    """The walk engine's standing pose: joint angles and the torso's pose over the robot frame."""
    from teleolearn.sim.walk.engine import WalkEngine

    e = WalkEngine()
    T = np.linalg.inv(e.robot_frame()) @ e.robot.get_T_world_trunk()
    w = math.sqrt(max(0.0, 1 + T[0, 0] + T[1, 1] + T[2, 2])) / 2
    quat = [w, (T[2, 1] - T[1, 2]) / (4 * w), (T[0, 2] - T[2, 0]) / (4 * w), (T[1, 0] - T[0, 1]) / (4 * w)]
    names = [j["name"] for j in load_facts()["joints"]]
    return {"joints": {n: float(e.robot.get_joint(n)) for n in names},
            "torso_pos": [float(T[0, 3]), float(T[1, 3]), float(T[2, 3]) + SOLE_CLEARANCE],
            "torso_quat": [float(v) for v in quat], "height": float(T[2, 3]) + SOLE_CLEARANCE}


def main() -> None:
    facts = load_facts()
    (HERE / "nao.urdf").write_text(build_urdf(facts))
    stand = compute_stand()
    STAND_FILE.write_text(json.dumps(stand, indent=1) + "\n")
    (HERE / "nao.xml").write_text(build_mjcf(facts, stand))
    (HERE / "scene.xml").write_text(SCENE)
    print("wrote nao.xml, scene.xml, nao.urdf in", HERE)


if __name__ == "__main__":
    main()
