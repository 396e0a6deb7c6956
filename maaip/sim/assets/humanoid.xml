<!--
  maaip fighter: a 15-body, 28-DoF humanoid with the AMP/ASE topology, our own dimensions.

  Frames: z up, x forward (the fighter faces +x), y to its left. Body origins sit at joint
  centres. Three-DoF joints are three hinges about the body's x, y, z axes, applied in that
  order (MuJoCo composes a body's joints left to right), so the joint rotation is
  R = Rx(q_x) Ry(q_y) Rz(q_z): intrinsic XYZ Euler angles.

  Sign conventions (positive angle):
    abdomen_y / neck_y: bend forward; hip_y: leg backward (extension);
    shoulder_y: arm backward; elbow, knee: flexion; ankle_y: toes down.

  Stand height 1.66 m, mass 50.8 kg. Hands are glove-sized spheres (boxing).
  PD control: position actuators (kp) with velocity damping (kv); no passive springs.
  Armature 0.05 on every hinge: with 0.02 the forearms chatter (velocity flipping sign each
  step) whenever a servo saturates its force limit, since the clamped kv term is explicit.
  This file holds one fighter and no floor: maaip.sim.scene attaches copies of it.
-->
<mujoco model="maaip_fighter">
  <compiler angle="degree" autolimits="true"/>
  <option timestep="0.0083333333" integrator="implicitfast"/>

  <default>
    <joint type="hinge" armature="0.05" damping="0" stiffness="0" limited="true"/>
    <geom condim="3" friction="1.0 0.05 0.01" rgba="0.75 0.62 0.5 1"/>
    <position inheritrange="1" forcelimited="true"/>
    <default class="abdomen">
      <position kp="1000" kv="100" forcerange="-200 200"/>
    </default>
    <default class="neck">
      <position kp="100" kv="10" forcerange="-50 50"/>
    </default>
    <default class="shoulder">
      <position kp="400" kv="40" forcerange="-100 100"/>
    </default>
    <default class="elbow">
      <position kp="300" kv="30" forcerange="-70 70"/>
    </default>
    <default class="hip">
      <position kp="500" kv="50" forcerange="-200 200"/>
    </default>
    <default class="knee">
      <position kp="500" kv="50" forcerange="-150 150"/>
    </default>
    <default class="ankle">
      <position kp="400" kv="40" forcerange="-90 90"/>
    </default>
    <default class="glove">
      <geom rgba="0.75 0.1 0.1 1"/>
    </default>
  </default>

  <worldbody>
    <body name="pelvis" pos="0 0 0.98">
      <freejoint name="root"/>
      <geom name="pelvis" type="capsule" fromto="0 -0.07 0 0 0.07 0" size="0.095" mass="10"/>

      <body name="torso" pos="0 0 0.10">
        <joint name="abdomen_x" axis="1 0 0" range="-35 35"/>
        <joint name="abdomen_y" axis="0 1 0" range="-30 80"/>
        <joint name="abdomen_z" axis="0 0 1" range="-45 45"/>
        <geom name="waist" type="capsule" fromto="0 -0.07 0.05 0 0.07 0.05" size="0.085" mass="4"/>
        <geom name="chest" type="capsule" fromto="0 -0.08 0.22 0 0.08 0.22" size="0.11" mass="11"/>

        <body name="head" pos="0 0 0.33">
          <joint name="neck_x" axis="1 0 0" range="-45 45"/>
          <joint name="neck_y" axis="0 1 0" range="-50 70"/>
          <joint name="neck_z" axis="0 0 1" range="-75 75"/>
          <geom name="neck" type="capsule" fromto="0 0 0 0 0 0.05" size="0.05" mass="0.5"/>
          <geom name="head" type="sphere" pos="0 0 0.14" size="0.105" mass="3.5"/>
        </body>

        <body name="right_upper_arm" pos="0 -0.21 0.26">
          <joint name="right_shoulder_x" axis="1 0 0" range="-170 50"/>
          <joint name="right_shoulder_y" axis="0 1 0" range="-170 60"/>
          <joint name="right_shoulder_z" axis="0 0 1" range="-90 90"/>
          <geom name="right_upper_arm" type="capsule" fromto="0 0 -0.03 0 0 -0.24" size="0.045" mass="1.4"/>
          <body name="right_lower_arm" pos="0 0 -0.28">
            <joint name="right_elbow" axis="0 -1 0" range="-5 150"/>
            <geom name="right_lower_arm" type="capsule" fromto="0 0 -0.02 0 0 -0.21" size="0.038" mass="0.8"/>
            <body name="right_hand" pos="0 0 -0.27">
              <geom name="right_hand" class="glove" type="sphere" pos="0 0 -0.06" size="0.065" mass="0.6"/>
            </body>
          </body>
        </body>

        <body name="left_upper_arm" pos="0 0.21 0.26">
          <joint name="left_shoulder_x" axis="1 0 0" range="-50 170"/>
          <joint name="left_shoulder_y" axis="0 1 0" range="-170 60"/>
          <joint name="left_shoulder_z" axis="0 0 1" range="-90 90"/>
          <geom name="left_upper_arm" type="capsule" fromto="0 0 -0.03 0 0 -0.24" size="0.045" mass="1.4"/>
          <body name="left_lower_arm" pos="0 0 -0.28">
            <joint name="left_elbow" axis="0 -1 0" range="-5 150"/>
            <geom name="left_lower_arm" type="capsule" fromto="0 0 -0.02 0 0 -0.21" size="0.038" mass="0.8"/>
            <body name="left_hand" pos="0 0 -0.27">
              <geom name="left_hand" class="glove" type="sphere" pos="0 0 -0.06" size="0.065" mass="0.6"/>
            </body>
          </body>
        </body>
      </body>

      <body name="right_thigh" pos="0 -0.08 -0.04">
        <joint name="right_hip_x" axis="1 0 0" range="-70 25"/>
        <joint name="right_hip_y" axis="0 1 0" range="-120 30"/>
        <joint name="right_hip_z" axis="0 0 1" range="-45 45"/>
        <geom name="right_thigh" type="capsule" fromto="0 0 -0.04 0 0 -0.38" size="0.06" mass="5"/>
        <body name="right_shin" pos="0 0 -0.44">
          <joint name="right_knee" axis="0 1 0" range="-3 150"/>
          <geom name="right_shin" type="capsule" fromto="0 0 -0.03 0 0 -0.37" size="0.05" mass="2.3"/>
          <body name="right_foot" pos="0 0 -0.43">
            <joint name="right_ankle_x" axis="1 0 0" range="-30 30"/>
            <joint name="right_ankle_y" axis="0 1 0" range="-30 50"/>
            <joint name="right_ankle_z" axis="0 0 1" range="-30 30"/>
            <geom name="right_foot" type="box" pos="0.05 0 -0.045" size="0.11 0.045 0.025" mass="0.8"/>
          </body>
        </body>
      </body>

      <body name="left_thigh" pos="0 0.08 -0.04">
        <joint name="left_hip_x" axis="1 0 0" range="-25 70"/>
        <joint name="left_hip_y" axis="0 1 0" range="-120 30"/>
        <joint name="left_hip_z" axis="0 0 1" range="-45 45"/>
        <geom name="left_thigh" type="capsule" fromto="0 0 -0.04 0 0 -0.38" size="0.06" mass="5"/>
        <body name="left_shin" pos="0 0 -0.44">
          <joint name="left_knee" axis="0 1 0" range="-3 150"/>
          <geom name="left_shin" type="capsule" fromto="0 0 -0.03 0 0 -0.37" size="0.05" mass="2.3"/>
          <body name="left_foot" pos="0 0 -0.43">
            <joint name="left_ankle_x" axis="1 0 0" range="-30 30"/>
            <joint name="left_ankle_y" axis="0 1 0" range="-30 50"/>
            <joint name="left_ankle_z" axis="0 0 1" range="-30 30"/>
            <geom name="left_foot" type="box" pos="0.05 0 -0.045" size="0.11 0.045 0.025" mass="0.8"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="abdomen_x" joint="abdomen_x" class="abdomen"/>
    <position name="abdomen_y" joint="abdomen_y" class="abdomen"/>
    <position name="abdomen_z" joint="abdomen_z" class="abdomen"/>
    <position name="neck_x" joint="neck_x" class="neck"/>
    <position name="neck_y" joint="neck_y" class="neck"/>
    <position name="neck_z" joint="neck_z" class="neck"/>
    <position name="right_shoulder_x" joint="right_shoulder_x" class="shoulder"/>
    <position name="right_shoulder_y" joint="right_shoulder_y" class="shoulder"/>
    <position name="right_shoulder_z" joint="right_shoulder_z" class="shoulder"/>
    <position name="right_elbow" joint="right_elbow" class="elbow"/>
    <position name="left_shoulder_x" joint="left_shoulder_x" class="shoulder"/>
    <position name="left_shoulder_y" joint="left_shoulder_y" class="shoulder"/>
    <position name="left_shoulder_z" joint="left_shoulder_z" class="shoulder"/>
    <position name="left_elbow" joint="left_elbow" class="elbow"/>
    <position name="right_hip_x" joint="right_hip_x" class="hip"/>
    <position name="right_hip_y" joint="right_hip_y" class="hip"/>
    <position name="right_hip_z" joint="right_hip_z" class="hip"/>
    <position name="right_knee" joint="right_knee" class="knee"/>
    <position name="right_ankle_x" joint="right_ankle_x" class="ankle"/>
    <position name="right_ankle_y" joint="right_ankle_y" class="ankle"/>
    <position name="right_ankle_z" joint="right_ankle_z" class="ankle"/>
    <position name="left_hip_x" joint="left_hip_x" class="hip"/>
    <position name="left_hip_y" joint="left_hip_y" class="hip"/>
    <position name="left_hip_z" joint="left_hip_z" class="hip"/>
    <position name="left_knee" joint="left_knee" class="knee"/>
    <position name="left_ankle_x" joint="left_ankle_x" class="ankle"/>
    <position name="left_ankle_y" joint="left_ankle_y" class="ankle"/>
    <position name="left_ankle_z" joint="left_ankle_z" class="ankle"/>
  </actuator>
</mujoco>
