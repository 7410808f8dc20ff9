<?xml version="1.0"?>
<!-- cloudtrack's swarm bus: what has no standard MAVLink home (DESIGN.md, "Swarm bus").
     Every daemon sends CT_MEMBER_STATE each control tick; each group's leader node adds, in the
     same datagram, CT_GROUP_STATE (the virtual leader and the mission state of the group) and
     the messages that complete it: one CT_PATCH per patch the group cancels or holds, CT_SEARCH
     while it searches, CT_FORCED_LEG while it leaves a found maximum. Leader and mission values
     are doubles, so that a node taking the group over continues from exactly the state the
     previous one broadcast. Positions in the wind frame (w) or NED (ned) as the names say; times
     are vehicle time (sim time), times in seconds as doubles where the mission keeps them so. -->
<mavlink>
  <include>common.xml</include>
  <version>3</version>
  <dialect>43</dialect>
  <enums>
    <enum name="CT_ROLE">
      <description>What a daemon does in its group.</description>
      <entry value="0" name="CT_ROLE_FOLLOWER"><description>Follows the group's virtual leader.</description></entry>
      <entry value="1" name="CT_ROLE_LEADER_NODE"><description>Computes and broadcasts the group's virtual leader.</description></entry>
    </enum>
    <enum name="CT_PHASE">
      <description>Mission phase of a group (companion.control.mission.Phase).</description>
      <entry value="0" name="CT_PHASE_SEARCH"><description>No usable gradient: search pattern or forced leg.</description></entry>
      <entry value="1" name="CT_PHASE_TRACK"><description>Following the gradient into the holding circle.</description></entry>
      <entry value="2" name="CT_PHASE_HOLD"><description>One UAV circling its found maximum for good.</description></entry>
    </enum>
    <enum name="CT_PATCH_KIND">
      <entry value="0" name="CT_PATCH_CANCELLED"><description>A found patch the group subtracts (amplitude already scaled).</description></entry>
      <entry value="1" name="CT_PATCH_HOLDING"><description>The patch a holding group circles.</description></entry>
      <entry value="2" name="CT_PATCH_PENDING"><description>A converged group's found patch, waiting for the release heading to split.</description></entry>
    </enum>
  </enums>
  <messages>
    <message id="43000" name="CT_MEMBER_STATE">
      <description>One UAV's state, sent by its daemon every control tick.</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Vehicle time of the sample.</field>
      <field type="float[3]" name="pos_ned" units="m">Position, NED.</field>
      <field type="float[3]" name="vel_ned" units="m/s">Velocity, NED.</field>
      <field type="float[3]" name="acc_cmd_ned" units="m/s/s">The acceleration the limited command achieves, NED: the a_o,j of Eq. (40) for its neighbours.</field>
      <field type="float" name="density">Particle density measured at pos_ned (sensor units).</field>
      <field type="float" name="formation_error" units="m">|p - p_d| (Eq. 8); NaN while it flies no leader.</field>
      <field type="uint8_t" name="group_id">The group this UAV flies in (255: none yet).</field>
      <field type="uint8_t" name="role" enum="CT_ROLE">Its role there.</field>
      <field type="uint8_t" name="handoff_request">A mission script asked this UAV's daemon for UAV n to stay at the next maximum (0: none).</field>
    </message>
    <message id="43001" name="CT_GROUP_STATE">
      <description>A group's virtual leader (Eq. 16-22) and mission state, from its leader node.</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">The leader state's time, rounded.</field>
      <field type="double" name="t" units="s">The leader state's time.</field>
      <field type="double[3]" name="pos_w" units="m">Leader position, wind frame.</field>
      <field type="double" name="chi" units="rad">Heading, wind frame.</field>
      <field type="double" name="gamma" units="rad">Flight-path angle.</field>
      <field type="double" name="chi_dot" units="rad/s">Heading rate.</field>
      <field type="double" name="gamma_dot" units="rad/s">Flight-path angle rate.</field>
      <field type="double" name="chi_ddot" units="rad/s/s">Eq. (16).</field>
      <field type="double" name="gamma_ddot" units="rad/s/s">Eq. (17).</field>
      <field type="double" name="speed" units="m/s">V.</field>
      <field type="double" name="lost_since" units="s">TRACK: since when the gradient is insignificant (NaN: it is not).</field>
      <field type="double[3]" name="acquired_w" units="m">Where the gradient was acquired (NaN: unknown).</field>
      <field type="double[3]" name="estimate_w" units="m">TRACK: the latest maximum estimate (NaN: none).</field>
      <field type="double" name="release_heading" units="rad">Converged, waiting to split: the release heading (NaN: not waiting).</field>
      <field type="uint8_t" name="group_id">Group id.</field>
      <field type="uint8_t" name="phase" enum="CT_PHASE">Mission phase.</field>
      <field type="uint8_t" name="releases">Hand-offs this group has made.</field>
      <field type="uint8_t" name="has_leader">0: a holder's new group, whose only member starts its own leader.</field>
      <field type="uint8_t" name="requested_holder">Accepted hand-off request (0: none).</field>
      <field type="uint8_t" name="n_patches">CT_PATCH messages that complete this state.</field>
      <field type="uint8_t" name="has_search">1: a CT_SEARCH completes this state.</field>
      <field type="uint8_t" name="has_forced_leg">1: a CT_FORCED_LEG completes this state.</field>
      <field type="uint8_t" name="formed">1: the formation has converged once (ct:formed was sent).</field>
      <field type="uint8_t[16]" name="members">System ids in formation order, 0-padded.</field>
    </message>
    <message id="43002" name="CT_PATCH">
      <description>A found patch (Eq. 23) of a group's state.</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Stamp of the CT_GROUP_STATE it completes.</field>
      <field type="double[3]" name="center_w" units="m">Estimated maximum, wind frame.</field>
      <field type="double" name="amplitude">A of Eq. (23).</field>
      <field type="double" name="sigma" units="m">sigma of Eq. (23).</field>
      <field type="double" name="t_found" units="s">Time of the hand-off.</field>
      <field type="double" name="altitude_se" units="m">Standard error of center_w's altitude; inf where the finding group did not observe the vertical gradient.</field>
      <field type="uint8_t" name="group_id">Group id.</field>
      <field type="uint8_t" name="index">0-based, in the group's order.</field>
      <field type="uint8_t" name="kind" enum="CT_PATCH_KIND">Cancelled or held.</field>
      <field type="uint8_t" name="holder">System id of the UAV that stays at it.</field>
    </message>
    <message id="43003" name="CT_SEARCH">
      <description>A group's expanding-square search (companion.control.search.SearchState).</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Stamp of the CT_GROUP_STATE it completes.</field>
      <field type="double[3]" name="origin_w" units="m">Where the search started.</field>
      <field type="double[3]" name="leg_start_w" units="m">Where the current leg began.</field>
      <field type="double" name="heading0" units="rad">Heading of the first leg.</field>
      <field type="double" name="leg_length" units="m">L.</field>
      <field type="double" name="t_start" units="s">When the search started.</field>
      <field type="uint16_t" name="leg_index">Current leg.</field>
      <field type="uint8_t" name="group_id">Group id.</field>
    </message>
    <message id="43004" name="CT_FORCED_LEG">
      <description>The straight leg a group flies after a release (companion.control.mission.ForcedLeg).</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Stamp of the CT_GROUP_STATE it completes.</field>
      <field type="double[3]" name="center_w" units="m">The found patch's centre.</field>
      <field type="double" name="heading" units="rad">Heading, wind frame.</field>
      <field type="double" name="margin" units="m">The leg ends this far past the centre.</field>
      <field type="uint8_t" name="group_id">Group id.</field>
    </message>
  </messages>
</mavlink>
