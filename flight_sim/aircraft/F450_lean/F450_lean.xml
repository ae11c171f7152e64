<?xml version="1.0" ?>

<!--
  JSBSim's F450 (the jsbsim package's aircraft/F450, whose Metrics, Mass, Gear, Propulsion,
  Effectors and Aero files are copied here unchanged) without what flight_sim never uses, for
  speed (bench/flight_sim.py):

  - the IMU, baro and GPS sensor systems: nothing in the model reads their outputs but the SCAS
    below, and flight_sim reads the true states;
  - the pilot inputs, the rate SCAS and the mixer of FlightControl.xml: the SCAS is disengaged
    (fcs/ScasEngage 0.0), so its commands are exactly 0 and each motor's ESC command is the
    collective plus the per-motor external command, which is all FlightControl.xml keeps.

  The copied files are JSBSim's (jsbsim 1.3.3, LGPL 2.1: the package's COPYING), as is this
  model's layout; only FlightControl.xml and this file were cut down.

  tests/flight_sim/test_lean_model.py flies this model and the stock F450 side by side (with
  turbulence, take-off, hover, a hop and landing) and requires the same states to the last bit.
-->
<fdm_config name="F450_lean" release="ALPHA" version="3.0">
    <fileheader/>

    <metrics file="Metrics.xml"/>

    <mass_balance file="Mass.xml"/>

    <ground_reactions file="Gear.xml"/>

    <propulsion file="Propulsion.xml"/>

    <system file="Effectors.xml"/>

    <flight_control file="FlightControl.xml"/>

    <aerodynamics file="Aero.xml"/>

</fdm_config>
