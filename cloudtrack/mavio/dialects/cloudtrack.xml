<?xml version="1.0"?>
<!-- cloudtrack's swarm bus: what has no standard MAVLink home (DESIGN.md, "Swarm bus").
     Every daemon broadcasts CT_MEMBER_STATE each control tick; each group's leader node adds
     CT_GROUP_STATE (the virtual leader and the mission state), one CT_PATCH per patch the group
     cancels or holds and, while the group searches, CT_SEARCH. Positions in the wind frame (w)
     or NED (ned) as the field names say; times are the sender's vehicle time (sim time). -->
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
      <entry value="0" name="CT_PATCH_CANCELLED"><description>A found patch the group's searchers subtract.</description></entry>
      <entry value="1" name="CT_PATCH_HOLDING"><description>The patch a holder circles.</description></entry>
    </enum>
  </enums>
  <messages>
    <message id="43000" name="CT_MEMBER_STATE">
      <description>One UAV's state, sent by its daemon every control tick.</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Vehicle time of the sample.</field>
      <field type="float[3]" name="pos_ned" units="m">Position, NED.</field>
      <field type="float[3]" name="vel_ned" units="m/s">Velocity, NED.</field>
      <field type="float[3]" name="acc_cmd_ned" units="m/s/s">Commanded acceleration of Eq. (40), NED.</field>
      <field type="float" name="density">Particle density measured at pos_ned (sensor units).</field>
      <field type="uint8_t" name="group_id">The group this UAV flies in.</field>
      <field type="uint8_t" name="role" enum="CT_ROLE">Its role there.</field>
    </message>
    <message id="43001" name="CT_GROUP_STATE">
      <description>A group's virtual leader (Eq. 16-22) and mission state, from its leader node.</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Time the leader state is for.</field>
      <field type="float[3]" name="pos_w" units="m">Leader position, wind frame.</field>
      <field type="float" name="chi" units="rad">Heading, wind frame.</field>
      <field type="float" name="gamma" units="rad">Flight-path angle.</field>
      <field type="float" name="chi_dot" units="rad/s">Heading rate.</field>
      <field type="float" name="gamma_dot" units="rad/s">Flight-path angle rate.</field>
      <field type="float" name="chi_ddot" units="rad/s/s">Eq. (16).</field>
      <field type="float" name="gamma_ddot" units="rad/s/s">Eq. (17).</field>
      <field type="float" name="speed" units="m/s">V.</field>
      <field type="uint8_t" name="group_id">Group id.</field>
      <field type="uint8_t" name="phase" enum="CT_PHASE">Mission phase.</field>
      <field type="uint8_t" name="releases">Hand-offs this group has made.</field>
      <field type="uint8_t" name="n_patches">CT_PATCH messages that complete this state.</field>
      <field type="uint8_t" name="has_search">1 when a CT_SEARCH completes this state.</field>
      <field type="uint8_t[16]" name="members">System ids in formation order, 0-padded.</field>
    </message>
  </messages>
</mavlink>
