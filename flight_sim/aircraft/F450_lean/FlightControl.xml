<?xml version="1.0" ?>
<!--
  The stock F450 FlightControl.xml reduced to what acts while its SCAS is disengaged: the ESC
  command of each motor is fcs/throttle-cmd-norm (the mixer's heave path, gain 1) plus the
  motor's external command. The stock mixer adds the disengaged SCAS's roll, pitch and yaw
  commands, which are exactly 0, so the sums are the same to the bit.
-->
<flight_control name="FCS: quad-copter (lean)">
  <property value="0.0">fcs/cmdFR_ext_nd</property>
  <property value="0.0">fcs/cmdAL_ext_nd</property>
  <property value="0.0">fcs/cmdFL_ext_nd</property>
  <property value="0.0">fcs/cmdAR_ext_nd</property>

  <channel name="External Input Summations">
    <summer>
      <input>fcs/throttle-cmd-norm</input>
      <input>fcs/cmdFR_ext_nd</input>
      <output>fcs/cmdEscFR_nd</output>
    </summer>
    <summer>
      <input>fcs/throttle-cmd-norm</input>
      <input>fcs/cmdAL_ext_nd</input>
      <output>fcs/cmdEscAL_nd</output>
    </summer>
    <summer>
      <input>fcs/throttle-cmd-norm</input>
      <input>fcs/cmdFL_ext_nd</input>
      <output>fcs/cmdEscFL_nd</output>
    </summer>
    <summer>
      <input>fcs/throttle-cmd-norm</input>
      <input>fcs/cmdAR_ext_nd</input>
      <output>fcs/cmdEscAR_nd</output>
    </summer>
  </channel>
</flight_control>
