<!-- The task's world: floor, light, the orange ball (a marker of the target: it does not collide). -->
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
