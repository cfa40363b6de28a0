<?xml version="1.0"?>
<!--
  The heliform formation dialect: common.xml plus formation messages for fleets of helicopters.

  Message ids 46000-46004 and command ids 46100-46101 are used by no public dialect
  (checked against every XML shipped with pymavlink 2.4.50; 42000 belongs to icarous.xml).
  docs/protocol.md describes the protocol (who sends what, when, and every answer).
  Regenerate the Python module with: python -m heliform.mavlink.generate

  MAV_MODE_PROPERTY, AVAILABLE_MODES (435), CURRENT_MODE (436) and AVAILABLE_MODES_MONITOR (437) are
  copied unchanged from MAVLink's development.xml (pymavlink 2.4.50): the standard-modes messages a
  client lists modes by name with (docs/protocol.md, flight modes). Including all of development.xml
  would bring its other work-in-progress messages too.
-->
<mavlink>
  <include>common.xml</include>
  <version>1</version>
  <dialect>46</dialect>
  <enums>
    <!-- from development.xml -->
    <enum name="MAV_MODE_PROPERTY" bitmask="true">
      <description>Mode properties.
      </description>
      <entry value="1" name="MAV_MODE_PROPERTY_ADVANCED">
        <description>If set, this mode is an advanced mode.
          For example a rate-controlled manual mode might be advanced, whereas a position-controlled manual mode is not.
          A GCS can optionally use this flag to configure the UI for its intended users.
        </description>
      </entry>
      <entry value="2" name="MAV_MODE_PROPERTY_NOT_USER_SELECTABLE">
        <description>If set, this mode should not be added to the list of selectable modes.
          The mode might still be selected by the FC directly (for example as part of a failsafe).
        </description>
      </entry>
    </enum>
    <enum name="HELIFORM_FORMATION_REASON">
      <description>Why a vehicle refused a formation request (HELIFORM_FORMATION_ACK.reason).</description>
      <entry value="0" name="HELIFORM_FORMATION_REASON_NONE">
        <description>Accepted.</description>
      </entry>
      <entry value="1" name="HELIFORM_FORMATION_REASON_INCOMPLETE">
        <description>Not every slot of the formation arrived before the commit (detail: the missing vehicles). Resend the slots and the commit.</description>
      </entry>
      <entry value="2" name="HELIFORM_FORMATION_REASON_WRONG_COUNT">
        <description>slot_count differs from the number of followers of the fleet, or a vehicle_id is outside 1..slot_count.</description>
      </entry>
      <entry value="3" name="HELIFORM_FORMATION_REASON_DUPLICATE_SLOTS">
        <description>Two slots are closer than the minimum separation (detail: the two vehicles).</description>
      </entry>
      <entry value="4" name="HELIFORM_FORMATION_REASON_NO_SPANNING_TREE">
        <description>Some follower cannot be reached from the leader along the graph's edges (detail: the unreachable vehicles).</description>
      </entry>
      <entry value="5" name="HELIFORM_FORMATION_REASON_ACTIVATION_TOO_SOON">
        <description>The activation time is in the past or closer than the minimum lead time on this vehicle's link clock.</description>
      </entry>
      <entry value="6" name="HELIFORM_FORMATION_REASON_NON_FINITE">
        <description>A slot offset or the transition duration is NaN or infinite, or an offset exceeds the range (detail: the vehicles).</description>
      </entry>
      <entry value="7" name="HELIFORM_FORMATION_REASON_WRONG_LEADER">
        <description>leader_system_id is not the fleet's virtual leader.</description>
      </entry>
      <entry value="8" name="HELIFORM_FORMATION_REASON_BUSY">
        <description>Another formation is pending (not yet in force): cancel it first.</description>
      </entry>
      <entry value="9" name="HELIFORM_FORMATION_REASON_TRANSITION_IN_PROGRESS">
        <description>The activation time falls inside the transition to the formation now in force.</description>
      </entry>
      <entry value="10" name="HELIFORM_FORMATION_REASON_BAD_TRANSITION">
        <description>The transition duration is not in (0, 600] s.</description>
      </entry>
      <entry value="11" name="HELIFORM_FORMATION_REASON_BAD_GRAPH">
        <description>A self-loop, or an in-neighbour bit outside the fleet (detail: the vehicles whose rows are wrong).</description>
      </entry>
      <entry value="12" name="HELIFORM_FORMATION_REASON_ALREADY_ACTIVE">
        <description>Cancel of a formation that is already in force.</description>
      </entry>
      <entry value="13" name="HELIFORM_FORMATION_REASON_BAD_ID">
        <description>formation_id 0 is reserved (the formation a vehicle starts with), or the id is already in force with other content.</description>
      </entry>
      <entry value="14" name="HELIFORM_FORMATION_REASON_ACTIVATION_TOO_LATE">
        <description>The activation time is more than the longest transition (600 s) ahead of the vehicle's link clock.</description>
      </entry>
      <entry value="15" name="HELIFORM_FORMATION_REASON_OUTSIDE_ENVELOPE">
        <description>A slot would put its vehicle outside its safety envelope (GF_ALT_MIN, GF_ALT_MAX, GF_MAX_HOR_DIST; detail: the vehicles).</description>
      </entry>
    </enum>
    <enum name="HELIFORM_FORMATION_OP">
      <description>Which request a HELIFORM_FORMATION_ACK answers.</description>
      <entry value="0" name="HELIFORM_FORMATION_OP_COMMIT">
        <description>HELIFORM_FORMATION_COMMIT.</description>
      </entry>
      <entry value="1" name="HELIFORM_FORMATION_OP_CANCEL">
        <description>HELIFORM_FORMATION_CANCEL.</description>
      </entry>
    </enum>
    <enum name="HELIFORM_FORMATION_FLAGS" bitmask="true">
      <description>Health bits of HELIFORM_FORMATION_STATUS.flags.</description>
      <entry value="1" name="HELIFORM_FORMATION_FLAGS_OUTER_OBSERVER_OK">
        <description>The outer (position) observer's estimate is finite.</description>
      </entry>
      <entry value="2" name="HELIFORM_FORMATION_FLAGS_INNER_OBSERVER_OK">
        <description>The inner (attitude) observer's estimate is finite.</description>
      </entry>
      <entry value="4" name="HELIFORM_FORMATION_FLAGS_OBSERVERS_ENABLED">
        <description>The controller variant uses the disturbance observers (not no-observer or pid).</description>
      </entry>
      <entry value="8" name="HELIFORM_FORMATION_FLAGS_NEIGHBOURS_FRESH">
        <description>Every sender of the graph in force (in-neighbours, and the leader if leader_link) was heard within one outer-loop period of link time.</description>
      </entry>
      <entry value="16" name="HELIFORM_FORMATION_FLAGS_LEADER_HEARD">
        <description>The leader's state was heard within 1 s of link time (formation_error is meaningful).</description>
      </entry>
      <entry value="32" name="HELIFORM_FORMATION_FLAGS_PENDING">
        <description>A formation is pending (pending_id, activation_time_usec).</description>
      </entry>
      <entry value="64" name="HELIFORM_FORMATION_FLAGS_TRANSITION">
        <description>The slots are moving (a reshape transition is in progress).</description>
      </entry>
    </enum>
    <enum name="MAV_CMD">
      <entry value="46100" name="MAV_CMD_HELIFORM_LEADER_CIRCLE" hasLocation="false" isDestination="false">
        <description>Virtual leader only: fly a level circle through the leader's present position, its centre radius metres north of it, starting from rest (the speed ramps up smoothly).</description>
        <param index="1" label="Radius" units="m" minValue="0.5" maxValue="1000">Radius of the circle.</param>
        <param index="2" label="Speed" units="m/s">Speed along the circle: positive clockwise seen from above (north to east), negative anticlockwise; |speed| in (0, 20].</param>
        <param index="3" label="Ramp" units="s" minValue="0">Time to reach the speed (0: 5 s).</param>
        <param index="4">Empty</param>
        <param index="5">Empty</param>
        <param index="6">Empty</param>
        <param index="7">Empty</param>
      </entry>
      <entry value="46101" name="MAV_CMD_HELIFORM_LEADER_FIGURE8" hasLocation="false" isDestination="false">
        <description>Virtual leader only: fly a level figure eight p = c + [A sin(phi), (B/2) sin(2 phi), 0] whose crossing c is the leader's present position, starting from rest (the phase rate ramps up smoothly).</description>
        <param index="1" label="A" units="m" minValue="0.5" maxValue="1000">North half-width.</param>
        <param index="2" label="B" units="m" minValue="0" maxValue="1000">East width of each lobe.</param>
        <param index="3" label="Speed" units="m/s">Speed at the crossing, in (0, 20].</param>
        <param index="4" label="Ramp" units="s" minValue="0">Time to reach the speed (0: 5 s).</param>
        <param index="5">Empty</param>
        <param index="6">Empty</param>
        <param index="7">Empty</param>
      </entry>
    </enum>
  </enums>
  <messages>
    <!-- from development.xml -->
    <message id="435" name="AVAILABLE_MODES">
      <description>Get information about a particular flight modes.
        The message can be enumerated or requested for a particular mode using MAV_CMD_REQUEST_MESSAGE.
        Specify 0 in param2 to request that the message is emitted for all available modes or the specific index for just one mode.
        The modes must be available/settable for the current vehicle/frame type.
        Each modes should only be emitted once (even if it is both standard and custom).
      </description>
      <field type="uint8_t" name="number_modes">The total number of available modes for the current vehicle type.</field>
      <field type="uint8_t" name="mode_index">The current mode index within number_modes, indexed from 1.</field>
      <field type="uint8_t" name="standard_mode" enum="MAV_STANDARD_MODE">Standard mode.</field>
      <field type="uint32_t" name="custom_mode">A bitfield for use for autopilot-specific flags</field>
      <field type="uint32_t" name="properties" enum="MAV_MODE_PROPERTY">Mode properties.</field>
      <field type="char[35]" name="mode_name">Name of custom mode, with null termination character. Should be omitted for standard modes.</field>
    </message>
    <message id="436" name="CURRENT_MODE">
      <description>Get the current mode.
        This should be emitted on any mode change, and broadcast at low rate (nominally 0.5 Hz).
        It may be requested using MAV_CMD_REQUEST_MESSAGE.
      </description>
      <field type="uint8_t" name="standard_mode" enum="MAV_STANDARD_MODE">Standard mode.</field>
      <field type="uint32_t" name="custom_mode">A bitfield for use for autopilot-specific flags</field>
      <field type="uint32_t" name="intended_custom_mode" invalid="0">The custom_mode of the mode that was last commanded by the user (for example, with MAV_CMD_DO_SET_STANDARD_MODE, MAV_CMD_DO_SET_MODE or via RC). This should usually be the same as custom_mode. It will be different if the vehicle is unable to enter the intended mode, or has left that mode due to a failsafe condition. 0 indicates the intended custom mode is unknown/not supplied</field>
    </message>
    <message id="437" name="AVAILABLE_MODES_MONITOR">
      <description>A change to the sequence number indicates that the set of AVAILABLE_MODES has changed.
        A receiver must re-request all available modes whenever the sequence number changes.
        This is only emitted after the first change and should then be broadcast at low rate (nominally 0.3 Hz) and on change.
      </description>
      <field type="uint8_t" name="seq">Sequence number. The value iterates sequentially whenever AVAILABLE_MODES changes (e.g. support for a new mode is added/removed dynamically).</field>
    </message>
    <message id="46000" name="HELIFORM_FORMATION_SLOT">
      <description>One row of a formation: the slot and the in-neighbours of follower vehicle_id. A ground station sends every row (slot_count of them) to every follower, then HELIFORM_FORMATION_COMMIT. Rows of the same formation_id replace each other; a row of another formation_id starts a new collection.</description>
      <field type="uint8_t" name="target_system">System ID (0: every follower).</field>
      <field type="uint8_t" name="target_component">Component ID (0 or 1).</field>
      <field type="uint16_t" name="formation_id">Formation identifier, 1..65535, chosen by the ground station (0 is the formation a vehicle starts with).</field>
      <field type="uint8_t" name="vehicle_id">System id of the follower this row belongs to, 1..slot_count.</field>
      <field type="uint8_t" name="slot_count">Number of followers in the formation (rows to expect).</field>
      <field type="float" name="north" units="m">Slot offset from the leader, north.</field>
      <field type="float" name="east" units="m">Slot offset from the leader, east.</field>
      <field type="float" name="down" units="m">Slot offset from the leader, down.</field>
      <field type="uint32_t" name="in_neighbours" display="bitmask">Followers this vehicle receives from: bit j-1 set = receives the state of system id j (unit weight).</field>
      <field type="uint8_t" name="leader_link">1: this vehicle receives the leader's state (unit weight); 0: it does not.</field>
    </message>
    <message id="46001" name="HELIFORM_FORMATION_COMMIT">
      <description>Validate the collected rows of formation_id and, if valid, put the formation in force at activation_time_usec. Answered by HELIFORM_FORMATION_ACK (op COMMIT). Repeating an accepted commit is harmless (answered ACCEPTED again).</description>
      <field type="uint8_t" name="target_system">System ID (0: every follower).</field>
      <field type="uint8_t" name="target_component">Component ID (0 or 1).</field>
      <field type="uint16_t" name="formation_id">Formation identifier of the rows to commit.</field>
      <field type="uint8_t" name="slot_count">Number of followers (must match the rows and the fleet).</field>
      <field type="uint8_t" name="leader_system_id">System id of the virtual leader the slots are relative to (must be the fleet's).</field>
      <field type="uint64_t" name="activation_time_usec" units="us">When the formation takes effect, on the fleet's link clock (simulated time in lockstep; see time_usec of HELIFORM_FORMATION_STATUS).</field>
      <field type="float" name="transition_s" units="s">Duration of the smooth (quintic) move from the present slots to the new ones, starting at the activation time; in (0, 600].</field>
    </message>
    <message id="46002" name="HELIFORM_FORMATION_CANCEL">
      <description>Drop the pending formation formation_id before it takes effect (a ground station sends it to every follower when any of them refused or did not answer). Answered by HELIFORM_FORMATION_ACK (op CANCEL).</description>
      <field type="uint8_t" name="target_system">System ID (0: every follower).</field>
      <field type="uint8_t" name="target_component">Component ID (0 or 1).</field>
      <field type="uint16_t" name="formation_id">The pending formation to drop.</field>
    </message>
    <message id="46003" name="HELIFORM_FORMATION_ACK">
      <description>A follower's answer to HELIFORM_FORMATION_COMMIT or HELIFORM_FORMATION_CANCEL, sent to the requester. A refusal also sends a STATUSTEXT with the reason in words.</description>
      <field type="uint16_t" name="formation_id">Formation identifier of the request.</field>
      <field type="uint8_t" name="op" enum="HELIFORM_FORMATION_OP">Which request this answers.</field>
      <field type="uint8_t" name="result" enum="MAV_RESULT">MAV_RESULT_ACCEPTED, or MAV_RESULT_DENIED with a reason.</field>
      <field type="uint8_t" name="reason" enum="HELIFORM_FORMATION_REASON">Why it was refused (NONE when accepted).</field>
      <field type="uint32_t" name="detail" display="bitmask">Followers concerned by the refusal: bit j-1 = system id j (meaning depends on reason).</field>
      <field type="uint64_t" name="activation_time_usec" units="us">The activation time of the accepted formation (0 otherwise).</field>
      <field type="uint8_t" name="target_system">System ID of the requester.</field>
      <field type="uint8_t" name="target_component">Component ID of the requester.</field>
    </message>
    <message id="46004" name="HELIFORM_FORMATION_STATUS">
      <description>A follower's formation state and health, streamed (default 4 Hz of link time; MAV_CMD_SET_MESSAGE_INTERVAL changes it, MAV_CMD_REQUEST_MESSAGE asks for one).</description>
      <field type="uint64_t" name="time_usec" units="us">Link-clock time of this status (simulated time in lockstep).</field>
      <field type="uint16_t" name="formation_id">Formation in force (0: the one the vehicle started with).</field>
      <field type="uint16_t" name="pending_id">Formation accepted but not yet in force (0: none).</field>
      <field type="uint64_t" name="activation_time_usec" units="us">Activation time of the pending formation (0: none).</field>
      <field type="float" name="formation_error" units="m">|p_i - (p_0 + delta_i)|: distance between this vehicle's position p_i and its slot delta_i relative to the newest leader state p_0 it has (extrapolated at the leader's velocity to time_usec). NaN if the leader was never heard.</field>
      <field type="float" name="consensus_error" units="m">|e_p| of the distributed law at its last outer step: the graph-weighted position error it drives to zero (NaN when not in FORMATION).</field>
      <field type="float" name="outer_disturbance" units="m/s/s">Norm of the outer (position) observer's disturbance estimate (NaN without observer).</field>
      <field type="float" name="inner_disturbance" units="rad/s/s">Norm of the inner (attitude) observer's disturbance estimate (NaN without observer).</field>
      <field type="float" name="slot_north" units="m">This vehicle's slot now (during a transition: where the slot is), north.</field>
      <field type="float" name="slot_east" units="m">Slot now, east.</field>
      <field type="float" name="slot_down" units="m">Slot now, down.</field>
      <field type="uint32_t" name="in_neighbours" display="bitmask">In-neighbours of the graph in force: bit j-1 = receives from system id j.</field>
      <field type="uint16_t" name="neighbour_age_max" units="ms">Largest age, on the link clock, of the newest state of any sender of the graph in force (in-neighbours, and the leader if leader_link); 65535: one was never heard or is older than 65 s.</field>
      <field type="uint16_t" name="flags" enum="HELIFORM_FORMATION_FLAGS" display="bitmask">Health bits.</field>
      <field type="uint8_t" name="neighbours">Number of in-neighbours (followers) in the graph in force.</field>
      <field type="uint8_t" name="leader_link">1: receives the leader in the graph in force.</field>
      <field type="uint8_t" name="mode">Flight mode (HEARTBEAT.custom_mode).</field>
    </message>
  </messages>
</mavlink>
