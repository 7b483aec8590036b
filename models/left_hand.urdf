<?xml version="1.0"?>
<robot name="dotglove_left_hand">
  <link name="palm">
    <inertial><mass value="0.148768"/><inertia ixx="1.49e-05" ixy="0" ixz="0" iyy="1.49e-05" iyz="0" izz="1.49e-05"/></inertial>
    <visual><origin xyz="0 0.039 0" rpy="0 -0 0"/><geometry><box size="0.07064 0.078 0.027"/></geometry></visual>
    <collision><origin xyz="0 0.039 0" rpy="0 -0 0"/><geometry><box size="0.07064 0.078 0.027"/></geometry></collision>
  </link>
  <link name="thumb_cmc">
  </link>
  <joint name="thumb_cmc_abd" type="revolute">
    <parent link="palm"/><child link="thumb_cmc"/>
    <origin xyz="-0.0265 0.025 0.0105" rpy="0 1.22173048 0.558505361"/>
    <axis xyz="-0.156434465 -0 0.987688341"/>
    <limit lower="0" upper="1.22173048" effort="10" velocity="20"/>
  </joint>
  <link name="thumb_metacarpal">
    <inertial><mass value="0.0292174"/><inertia ixx="2.92e-06" ixy="0" ixz="0" iyy="2.92e-06" iyz="0" izz="2.92e-06"/></inertial>
    <visual><origin xyz="0 0.02425915 0" rpy="-1.57079633 -0 0"/><geometry><cylinder radius="0.013845" length="0.0485183"/></geometry></visual>
    <visual><origin xyz="0 0 0" rpy="0 -0 0"/><geometry><sphere radius="0.0143"/></geometry></visual>
    <visual><origin xyz="0 0.0485183 0" rpy="0 -0 0"/><geometry><sphere radius="0.01339"/></geometry></visual>
    <collision><origin xyz="0 0.02425915 0" rpy="-1.57079633 -0 0"/><geometry><cylinder radius="0.013845" length="0.0485183"/></geometry></collision>
    <collision><origin xyz="0 0 0" rpy="0 -0 0"/><geometry><sphere radius="0.0143"/></geometry></collision>
    <collision><origin xyz="0 0.0485183 0" rpy="0 -0 0"/><geometry><sphere radius="0.01339"/></geometry></collision>
  </link>
  <joint name="thumb_cmc_flex" type="revolute">
    <parent link="thumb_cmc"/><child link="thumb_metacarpal"/>
    <origin xyz="0 0 0" rpy="0 -0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.34906585" upper="0.872664626" effort="10" velocity="20"/>
  </joint>
  <link name="thumb_proximal">
    <inertial><mass value="0.0155772"/><inertia ixx="1.56e-06" ixy="0" ixz="0" iyy="1.56e-06" iyz="0" izz="1.56e-06"/></inertial>
    <visual><origin xyz="0 0.0189434 0" rpy="-1.57079633 -0 0"/><geometry><cylinder radius="0.01144" length="0.0378868"/></geometry></visual>
    <visual><origin xyz="0 0 0" rpy="0 -0 0"/><geometry><sphere radius="0.01339"/></geometry></visual>
    <visual><origin xyz="0 0.0378868 0" rpy="0 -0 0"/><geometry><sphere radius="0.00949"/></geometry></visual>
    <collision><origin xyz="0 0.0189434 0" rpy="-1.57079633 -0 0"/><geometry><cylinder radius="0.01144" length="0.0378868"/></geometry></collision>
    <collision><origin xyz="0 0 0" rpy="0 -0 0"/><geometry><sphere radius="0.01339"/></geometry></collision>
    <collision><origin xyz="0 0.0378868 0" rpy="0 -0 0"/><geometry><sphere radius="0.00949"/></geometry></collision>
  </link>
  <joint name="thumb_mcp" type="revolute">
    <parent link="thumb_metacarpal"/><child link="thumb_proximal"/>
    <origin xyz="0 0.0485183 0" rpy="0 -0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="0" upper="0.872664626" effort="10" velocity="20"/>
  </joint>
  <link name="thumb_distal">
    <inertial><mass value="0.00828968"/><inertia ixx="8.29e-07" ixy="0" ixz="0" iyy="8.29e-07" iyz="0" izz="8.29e-07"/></inertial>
    <visual><origin xyz="0 0.0152707 0" rpy="-1.57079633 -0 0"/><geometry><cylinder radius="0.009295" length="0.0305414"/></geometry></visual>
    <visual><origin xyz="0 0 0" rpy="0 -0 0"/><geometry><sphere radius="0.00949"/></geometry></visual>
    <visual><origin xyz="0 0.0305414 0" rpy="0 -0 0"/><geometry><sphere radius="0.0091"/></geometry></visual>
    <collision><origin xyz="0 0.0152707 0" rpy="-1.57079633 -0 0"/><geometry><cylinder radius="0.009295" length="0.0305414"/></geometry></collision>
    <collision><origin xyz="0 0 0" rpy="0 -0 0"/><geometry><sphere radius="0.00949"/></geometry></collision>
    <collision><origin xyz="0 0.0305414 0" rpy="0 -0 0"/><geometry><sphere radius="0.0091"/></geometry></collision>
  </link>
  <joint name="thumb_ip" type="revolute">
    <parent link="thumb_proximal"/><child link="thumb_distal"/>
    <origin xyz="0 0.0378868 0" rpy="0 -0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.261799388" upper="1.3962634" effort="10" velocity="20"/>
  </joint>
  <link name="thumb_tip">
  </link>
  <joint name="thumb_tip_fixed" type="fixed">
    <parent link="thumb_distal"/><child link="thumb_tip"/>
    <origin xyz="0 0.0305414 0" rpy="0 -0 0"/>
  </joint>
  <link name="index_mcp">
  </link>
  <joint name="index_mcp_abd" type="revolute">
    <parent link="palm"/><child link="index_mcp"/>
    <origin xyz="-0.02997 0.0809 -0.011" rpy="0 -0 0.0698131701"/>
    <axis xyz="-0 -0 1"/>
    <limit lower="-0.34906585" upper="0.34906585" effort="10" velocity="20"/>
  </joint>
  <link name="index_proximal">
    <inertial><mass value="0.0174058"/><inertia ixx="1.74e-06" ixy="0" ixz="0" iyy="1.74e-06" iyz="0" izz="1.74e-06"/></inertial>
    <visual><origin xyz="0 0.02561225 0" rpy="-1.57079633 -0 0"/><geometry><cylinder radius="0.0104" length="0.0512245"/></geometry></visual>
    <visual><origin xyz="0 0 0" rpy="0 -0 0"/><geometry><sphere radius="0.01092"/></geometry></visual>
    <visual><origin xyz="0 0.0512245 0" rpy="0 -0 0"/><geometry><sphere radius="0.00988"/></geometry></visual>
    <collision><origin xyz="0 0.02561225 0" rpy="-1.57079633 -0 0"/><geometry><cylinder radius="0.0104" length="0.0512245"/></geometry></collision>
    <collision><origin xyz="0 0 0" rpy="0 -0 0"/><geometry><sphere radius="0.01092"/></geometry></collision>
    <collision><origin xyz="0 0.0512245 0" rpy="0 -0 0"/><geometry><sphere radius="0.00988"/></geometry></collision>
  </link>
  <joint name="index_mcp_flex" type="revolute">
    <parent link="index_mcp"/><child link="index_proximal"/>
    <origin xyz="0 0 0" rpy="0 -0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.523598776" upper="1.57079633" effort="10" velocity="20"/>
  </joint>
  <link name="index_middle">
    <inertial><mass value="0.0066867"/><inertia ixx="6.69e-07" ixy="0" ixz="0" iyy="6.69e-07" iyz="0" izz="6.69e-07"/></inertial>
    <visual><origin xyz="0 0.01382095 0" rpy="-1.57079633 -0 0"/><geometry><cylinder radius="0.008775" length="0.0276419"/></geometry></visual>
    <visual><origin xyz="0 0 0" rpy="0 -0 0"/><geometry><sphere radius="0.00988"/></geometry></visual>
    <visual><origin xyz="0 0.0276419 0" rpy="0 -0 0"/><geometry><sphere radius="0.00767"/></geometry></visual>
    <collision><origin xyz="0 0.01382095 0" rpy="-1.57079633 -0 0"/><geometry><cylinder radius="0.008775" length="0.0276419"/></geometry></collision>
    <collision><origin xyz="0 0 0" rpy="0 -0 0"/><geometry><sphere radius="0.00988"/></geometry></collision>
    <collision><origin xyz="0 0.0276419 0" rpy="0 -0 0"/><geometry><sphere radius="0.00767"/></geometry></collision>
  </link>
  <joint name="index_pip" type="revolute">
    <parent link="index_proximal"/><child link="index_middle"/>
    <origin xyz="0 0.0512245 0" rpy="0 -0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="0" upper="1.91986218" effort="10" velocity="20"/>
  </joint>
  <link name="index_distal">
    <inertial><mass value="0.00306638"/><inertia ixx="3.07e-07" ixy="0" ixz="0" iyy="3.07e-07" iyz="0" izz="3.07e-07"/></inertial>
    <visual><origin xyz="0 0.00937505 0" rpy="-1.57079633 -0 0"/><geometry><cylinder radius="0.007215" length="0.0187501"/></geometry></visual>
    <visual><origin xyz="0 0 0" rpy="0 -0 0"/><geometry><sphere radius="0.00767"/></geometry></visual>
    <visual><origin xyz="0 0.0187501 0" rpy="0 -0 0"/><geometry><sphere radius="0.00676"/></geometry></visual>
    <collision><origin xyz="0 0.00937505 0" rpy="-1.57079633 -0 0"/><geometry><cylinder radius="0.007215" length="0.0187501"/></geometry></collision>
    <collision><origin xyz="0 0 0" rpy="0 -0 0"/><geometry><sphere radius="0.00767"/></geometry></collision>
    <collision><origin xyz="0 0.0187501 0" rpy="0 -0 0"/><geometry><sphere radius="0.00676"/></geometry></collision>
  </link>
  <joint name="index_dip" type="revolute">
    <parent link="index_middle"/><child link="index_distal"/>
    <origin xyz="0 0.0276419 0" rpy="0 -0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.174532925" upper="1.57079633" effort="10" velocity="20"/>
  </joint>
  <link name="index_tip">
  </link>
  <joint name="index_tip_fixed" type="fixed">
    <parent link="index_distal"/><child link="index_tip"/>
    <origin xyz="0 0.0187501 0" rpy="0 -0 0"/>
  </joint>
  <link name="middle_mcp">
  </link>
  <joint name="middle_mcp_abd" type="revolute">
    <parent link="palm"/><child link="middle_mcp"/>
    <origin xyz="-0.006345 0.0806 -0.0115" rpy="0 -0 0"/>
    <axis xyz="-0 -0 1"/>
    <limit lower="-0.34906585" upper="0.34906585" effort="10" velocity="20"/>
  </joint>
  <link name="middle_proximal">
    <inertial><mass value="0.0166368"/><inertia ixx="1.66e-06" ixy="0" ixz="0" iyy="1.66e-06" iyz="0" izz="1.66e-06"/></inertial>
    <visual><origin xyz="0 0.02677205 0" rpy="-1.57079633 -0 0"/><geometry><cylinder radius="0.009945" length="0.0535441"/></geometry></visual>
    <visual><origin xyz="0 0 0" rpy="0 -0 0"/><geometry><sphere radius="0.01001"/></geometry></visual>
    <visual><origin xyz="0 0.0535441 0" rpy="0 -0 0"/><geometry><sphere radius="0.00988"/></geometry></visual>
    <collision><origin xyz="0 0.02677205 0" rpy="-1.57079633 -0 0"/><geometry><cylinder radius="0.009945" length="0.0535441"/></geometry></collision>
    <collision><origin xyz="0 0 0" rpy="0 -0 0"/><geometry><sphere radius="0.01001"/></geometry></collision>
    <collision><origin xyz="0 0.0535441 0" rpy="0 -0 0"/><geometry><sphere radius="0.00988"/></geometry></collision>
  </link>
  <joint name="middle_mcp_flex" type="revolute">
    <parent link="middle_mcp"/><child link="middle_proximal"/>
    <origin xyz="0 0 0" rpy="0 -0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.523598776" upper="1.57079633" effort="10" velocity="20"/>
  </joint>
  <link name="middle_middle">
    <inertial><mass value="0.00771544"/><inertia ixx="7.72e-07" ixy="0" ixz="0" iyy="7.72e-07" iyz="0" izz="7.72e-07"/></inertial>
    <visual><origin xyz="0 0.0164305 0" rpy="-1.57079633 -0 0"/><geometry><cylinder radius="0.008645" length="0.032861"/></geometry></visual>
    <visual><origin xyz="0 0 0" rpy="0 -0 0"/><geometry><sphere radius="0.00988"/></geometry></visual>
    <visual><origin xyz="0 0.032861 0" rpy="0 -0 0"/><geometry><sphere radius="0.00741"/></geometry></visual>
    <collision><origin xyz="0 0.0164305 0" rpy="-1.57079633 -0 0"/><geometry><cylinder radius="0.008645" length="0.032861"/></geometry></collision>
    <collision><origin xyz="0 0 0" rpy="0 -0 0"/><geometry><sphere radius="0.00988"/></geometry></collision>
    <collision><origin xyz="0 0.032861 0" rpy="0 -0 0"/><geometry><sphere radius="0.00741"/></geometry></collision>
  </link>
  <joint name="middle_pip" type="revolute">
    <parent link="middle_proximal"/><child link="middle_middle"/>
    <origin xyz="0 0.0535441 0" rpy="0 -0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="0" upper="1.91986218" effort="10" velocity="20"/>
  </joint>
  <link name="middle_distal">
    <inertial><mass value="0.00353825"/><inertia ixx="3.54e-07" ixy="0" ixz="0" iyy="3.54e-07" iyz="0" izz="3.54e-07"/></inertial>
    <visual><origin xyz="0 0.0104382 0" rpy="-1.57079633 -0 0"/><geometry><cylinder radius="0.007345" length="0.0208764"/></geometry></visual>
    <visual><origin xyz="0 0 0" rpy="0 -0 0"/><geometry><sphere radius="0.00741"/></geometry></visual>
    <visual><origin xyz="0 0.0208764 0" rpy="0 -0 0"/><geometry><sphere radius="0.00728"/></geometry></visual>
    <collision><origin xyz="0 0.0104382 0" rpy="-1.57079633 -0 0"/><geometry><cylinder radius="0.007345" length="0.0208764"/></geometry></collision>
    <collision><origin xyz="0 0 0" rpy="0 -0 0"/><geometry><sphere radius="0.00741"/></geometry></collision>
    <collision><origin xyz="0 0.0208764 0" rpy="0 -0 0"/><geometry><sphere radius="0.00728"/></geometry></collision>
  </link>
  <joint name="middle_dip" type="revolute">
    <parent link="middle_middle"/><child link="middle_distal"/>
    <origin xyz="0 0.032861 0" rpy="0 -0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.174532925" upper="1.57079633" effort="10" velocity="20"/>
  </joint>
  <link name="middle_tip">
  </link>
  <joint name="middle_tip_fixed" type="fixed">
    <parent link="middle_distal"/><child link="middle_tip"/>
    <origin xyz="0 0.0208764 0" rpy="0 -0 0"/>
  </joint>
  <link name="ring_mcp">
  </link>
  <joint name="ring_mcp_abd" type="revolute">
    <parent link="palm"/><child link="ring_mcp"/>
    <origin xyz="0.013365 0.0793 -0.0057" rpy="0 -0 -0.0698131701"/>
    <axis xyz="-0 -0 1"/>
    <limit lower="-0.34906585" upper="0.34906585" effort="10" velocity="20"/>
  </joint>
  <link name="ring_proximal">
    <inertial><mass value="0.0135888"/><inertia ixx="1.36e-06" ixy="0" ixz="0" iyy="1.36e-06" iyz="0" izz="1.36e-06"/></inertial>
    <visual><origin xyz="0 0.02503235 0" rpy="-1.57079633 -0 0"/><geometry><cylinder radius="0.009295" length="0.0500647"/></geometry></visual>
    <visual><origin xyz="0 0 0" rpy="0 -0 0"/><geometry><sphere radius="0.00949"/></geometry></visual>
    <visual><origin xyz="0 0.0500647 0" rpy="0 -0 0"/><geometry><sphere radius="0.0091"/></geometry></visual>
    <collision><origin xyz="0 0.02503235 0" rpy="-1.57079633 -0 0"/><geometry><cylinder radius="0.009295" length="0.0500647"/></geometry></collision>
    <collision><origin xyz="0 0 0" rpy="0 -0 0"/><geometry><sphere radius="0.00949"/></geometry></collision>
    <collision><origin xyz="0 0.0500647 0" rpy="0 -0 0"/><geometry><sphere radius="0.0091"/></geometry></collision>
  </link>
  <joint name="ring_mcp_flex" type="revolute">
    <parent link="ring_mcp"/><child link="ring_proximal"/>
    <origin xyz="0 0 0" rpy="0 -0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.523598776" upper="1.57079633" effort="10" velocity="20"/>
  </joint>
  <link name="ring_middle">
    <inertial><mass value="0.00609614"/><inertia ixx="6.1e-07" ixy="0" ixz="0" iyy="6.1e-07" iyz="0" izz="6.1e-07"/></inertial>
    <visual><origin xyz="0 0.01594725 0" rpy="-1.57079633 -0 0"/><geometry><cylinder radius="0.0078" length="0.0318945"/></geometry></visual>
    <visual><origin xyz="0 0 0" rpy="0 -0 0"/><geometry><sphere radius="0.0091"/></geometry></visual>
    <visual><origin xyz="0 0.0318945 0" rpy="0 -0 0"/><geometry><sphere radius="0.0065"/></geometry></visual>
    <collision><origin xyz="0 0.01594725 0" rpy="-1.57079633 -0 0"/><geometry><cylinder radius="0.0078" length="0.0318945"/></geometry></collision>
    <collision><origin xyz="0 0 0" rpy="0 -0 0"/><geometry><sphere radius="0.0091"/></geometry></collision>
    <collision><origin xyz="0 0.0318945 0" rpy="0 -0 0"/><geometry><sphere radius="0.0065"/></geometry></collision>
  </link>
  <joint name="ring_pip" type="revolute">
    <parent link="ring_proximal"/><child link="ring_middle"/>
    <origin xyz="0 0.0500647 0" rpy="0 -0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="0" upper="1.91986218" effort="10" velocity="20"/>
  </joint>
  <link name="ring_distal">
    <inertial><mass value="0.0026366"/><inertia ixx="2.64e-07" ixy="0" ixz="0" iyy="2.64e-07" iyz="0" izz="2.64e-07"/></inertial>
    <visual><origin xyz="0 0.01034155 0" rpy="-1.57079633 -0 0"/><geometry><cylinder radius="0.00637" length="0.0206831"/></geometry></visual>
    <visual><origin xyz="0 0 0" rpy="0 -0 0"/><geometry><sphere radius="0.0065"/></geometry></visual>
    <visual><origin xyz="0 0.0206831 0" rpy="0 -0 0"/><geometry><sphere radius="0.00624"/></geometry></visual>
    <collision><origin xyz="0 0.01034155 0" rpy="-1.57079633 -0 0"/><geometry><cylinder radius="0.00637" length="0.0206831"/></geometry></collision>
    <collision><origin xyz="0 0 0" rpy="0 -0 0"/><geometry><sphere radius="0.0065"/></geometry></collision>
    <collision><origin xyz="0 0.0206831 0" rpy="0 -0 0"/><geometry><sphere radius="0.00624"/></geometry></collision>
  </link>
  <joint name="ring_dip" type="revolute">
    <parent link="ring_middle"/><child link="ring_distal"/>
    <origin xyz="0 0.0318945 0" rpy="0 -0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.174532925" upper="1.57079633" effort="10" velocity="20"/>
  </joint>
  <link name="ring_tip">
  </link>
  <joint name="ring_tip_fixed" type="fixed">
    <parent link="ring_distal"/><child link="ring_tip"/>
    <origin xyz="0 0.0206831 0" rpy="0 -0 0"/>
  </joint>
  <link name="little_mcp">
  </link>
  <joint name="little_mcp_abd" type="revolute">
    <parent link="palm"/><child link="little_mcp"/>
    <origin xyz="0.026325 0.0712 0.0034" rpy="0 -0 -0.157079633"/>
    <axis xyz="-0 -0 1"/>
    <limit lower="-0.34906585" upper="0.34906585" effort="10" velocity="20"/>
  </joint>
  <link name="little_proximal">
    <inertial><mass value="0.0103593"/><inertia ixx="1.04e-06" ixy="0" ixz="0" iyy="1.04e-06" iyz="0" izz="1.04e-06"/></inertial>
    <visual><origin xyz="0 0.0199099 0" rpy="-1.57079633 -0 0"/><geometry><cylinder radius="0.0091" length="0.0398198"/></geometry></visual>
    <visual><origin xyz="0 0 0" rpy="0 -0 0"/><geometry><sphere radius="0.01014"/></geometry></visual>
    <visual><origin xyz="0 0.0398198 0" rpy="0 -0 0"/><geometry><sphere radius="0.00806"/></geometry></visual>
    <collision><origin xyz="0 0.0199099 0" rpy="-1.57079633 -0 0"/><geometry><cylinder radius="0.0091" length="0.0398198"/></geometry></collision>
    <collision><origin xyz="0 0 0" rpy="0 -0 0"/><geometry><sphere radius="0.01014"/></geometry></collision>
    <collision><origin xyz="0 0.0398198 0" rpy="0 -0 0"/><geometry><sphere radius="0.00806"/></geometry></collision>
  </link>
  <joint name="little_mcp_flex" type="revolute">
    <parent link="little_mcp"/><child link="little_proximal"/>
    <origin xyz="0 0 0" rpy="0 -0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.523598776" upper="1.57079633" effort="10" velocity="20"/>
  </joint>
  <link name="little_middle">
    <inertial><mass value="0.00363228"/><inertia ixx="3.63e-07" ixy="0" ixz="0" iyy="3.63e-07" iyz="0" izz="3.63e-07"/></inertial>
    <visual><origin xyz="0 0.01130805 0" rpy="-1.57079633 -0 0"/><geometry><cylinder radius="0.00715" length="0.0226161"/></geometry></visual>
    <visual><origin xyz="0 0 0" rpy="0 -0 0"/><geometry><sphere radius="0.00806"/></geometry></visual>
    <visual><origin xyz="0 0.0226161 0" rpy="0 -0 0"/><geometry><sphere radius="0.00624"/></geometry></visual>
    <collision><origin xyz="0 0.01130805 0" rpy="-1.57079633 -0 0"/><geometry><cylinder radius="0.00715" length="0.0226161"/></geometry></collision>
    <collision><origin xyz="0 0 0" rpy="0 -0 0"/><geometry><sphere radius="0.00806"/></geometry></collision>
    <collision><origin xyz="0 0.0226161 0" rpy="0 -0 0"/><geometry><sphere radius="0.00624"/></geometry></collision>
  </link>
  <joint name="little_pip" type="revolute">
    <parent link="little_proximal"/><child link="little_middle"/>
    <origin xyz="0 0.0398198 0" rpy="0 -0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="0" upper="1.91986218" effort="10" velocity="20"/>
  </joint>
  <link name="little_distal">
    <inertial><mass value="0.00193275"/><inertia ixx="1.93e-07" ixy="0" ixz="0" iyy="1.93e-07" iyz="0" izz="1.93e-07"/></inertial>
    <visual><origin xyz="0 0.00898845 0" rpy="-1.57079633 -0 0"/><geometry><cylinder radius="0.00585" length="0.0179769"/></geometry></visual>
    <visual><origin xyz="0 0 0" rpy="0 -0 0"/><geometry><sphere radius="0.00624"/></geometry></visual>
    <visual><origin xyz="0 0.0179769 0" rpy="0 -0 0"/><geometry><sphere radius="0.00546"/></geometry></visual>
    <collision><origin xyz="0 0.00898845 0" rpy="-1.57079633 -0 0"/><geometry><cylinder radius="0.00585" length="0.0179769"/></geometry></collision>
    <collision><origin xyz="0 0 0" rpy="0 -0 0"/><geometry><sphere radius="0.00624"/></geometry></collision>
    <collision><origin xyz="0 0.0179769 0" rpy="0 -0 0"/><geometry><sphere radius="0.00546"/></geometry></collision>
  </link>
  <joint name="little_dip" type="revolute">
    <parent link="little_middle"/><child link="little_distal"/>
    <origin xyz="0 0.0226161 0" rpy="0 -0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.174532925" upper="1.57079633" effort="10" velocity="20"/>
  </joint>
  <link name="little_tip">
  </link>
  <joint name="little_tip_fixed" type="fixed">
    <parent link="little_distal"/><child link="little_tip"/>
    <origin xyz="0 0.0179769 0" rpy="0 -0 0"/>
  </joint>
</robot>
