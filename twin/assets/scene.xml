<!-- Lab scene: the Robotino 4 on a 6 m x 4 m floor that covers the paper's 5 m x 2 m workspace
     (0 <= x <= 5, 0 <= y <= 2) with margin. The plane collides everywhere; its size is only drawn. -->
<mujoco model="robotino4 lab">
  <include file="robotino4.xml"/>

  <statistic center="2.5 1 0.2" extent="4"/>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="120" elevation="-25"/>
  </visual>

  <asset>
    <texture type="skybox" builtin="gradient" rgb1="0.3 0.5 0.7" rgb2="0 0 0" width="512" height="3072"/>
    <texture type="2d" name="floor" builtin="checker" mark="edge" rgb1="0.2 0.3 0.4" rgb2="0.1 0.2 0.3"
             markrgb="0.8 0.8 0.8" width="300" height="300"/>
    <material name="floor" texture="floor" texuniform="true" texrepeat="2 2" reflectance="0.1"/>
  </asset>

  <worldbody>
    <light pos="2.5 1 3" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" pos="2.5 1 0" size="3 2 0.05" material="floor"
          contype="1" conaffinity="1" friction="1 0.005 0.0001" solref="0.0125 1"/>
  </worldbody>
</mujoco>
