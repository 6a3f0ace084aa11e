<?xml version="1.0" encoding="UTF-8"?>
<!-- PlotJuggler 3 layout for vehicle_estimator (see README "PlotJuggler or Foxglove instead").
     Array elements are named by index as PlotJuggler's ROS 2 parser names them, in configuration
     order (config/estimator.yaml): parameters[0] = h, parameters[1] = b; sensors[0..3] = ax_front,
     ay_front, ax_rear, ay_rear. test/monitor/test_layouts.py checks this against the configuration. -->
<root>
 <tabbed_widget name="Main Window" parent="main_window">
  <Tab tab_name="parameters" containers="1">
   <Container>
    <DockSplitter orientation="-" sizes="0.500000;0.500000" count="2">
     <DockSplitter orientation="|" sizes="0.500000;0.500000" count="2">
      <DockArea name="parameter h">
       <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
        <range left="0" right="1" top="1" bottom="0"/>
        <limitY/>
        <curve name="/estimator/parameters/parameters[0]/value" color="#1f77b4"/>
        <curve name="/estimator/parameters/smoothed/parameters[0]/value" color="#9467bd"/>
        <curve name="h -2 sigma (clipped)" color="#9ecae1"/>
        <curve name="h +2 sigma (clipped)" color="#9ecae1"/>
        <curve name="/estimator/parameters/parameters[0]/lower" color="#555555"/>
        <curve name="/estimator/parameters/parameters[0]/upper" color="#555555"/>
       </plot>
      </DockArea>
      <DockArea name="parameter h sigma">
       <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
        <range left="0" right="1" top="1" bottom="0"/>
        <limitY/>
        <curve name="h log10 1-sigma" color="#1f77b4"/>
       </plot>
      </DockArea>
     </DockSplitter>
     <DockSplitter orientation="|" sizes="0.500000;0.500000" count="2">
      <DockArea name="parameter b">
       <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
        <range left="0" right="1" top="1" bottom="0"/>
        <limitY/>
        <curve name="/estimator/parameters/parameters[1]/value" color="#1f77b4"/>
        <curve name="/estimator/parameters/smoothed/parameters[1]/value" color="#9467bd"/>
        <curve name="b -2 sigma (clipped)" color="#9ecae1"/>
        <curve name="b +2 sigma (clipped)" color="#9ecae1"/>
        <curve name="/estimator/parameters/parameters[1]/lower" color="#555555"/>
        <curve name="/estimator/parameters/parameters[1]/upper" color="#555555"/>
       </plot>
      </DockArea>
      <DockArea name="parameter b sigma">
       <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
        <range left="0" right="1" top="1" bottom="0"/>
        <limitY/>
        <curve name="b log10 1-sigma" color="#1f77b4"/>
       </plot>
      </DockArea>
     </DockSplitter>
    </DockSplitter>
   </Container>
  </Tab>
  <Tab tab_name="states" containers="1">
   <Container>
    <DockSplitter orientation="|" sizes="0.500000;0.500000" count="2">
     <DockSplitter orientation="-" sizes="0.333333;0.333333;0.333333" count="3">
      <DockArea name="state u">
       <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
        <range left="0" right="1" top="1" bottom="0"/>
        <limitY/>
        <curve name="/estimator/state/u" color="#1f77b4"/>
        <curve name="/estimator/state/smoothed/u" color="#9467bd"/>
        <curve name="/vehicle/ground_truth/u" color="#d62728"/>
       </plot>
      </DockArea>
      <DockArea name="state v">
       <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
        <range left="0" right="1" top="1" bottom="0"/>
        <limitY/>
        <curve name="/estimator/state/v" color="#1f77b4"/>
        <curve name="/estimator/state/smoothed/v" color="#9467bd"/>
        <curve name="/vehicle/ground_truth/v" color="#d62728"/>
       </plot>
      </DockArea>
      <DockArea name="state r">
       <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
        <range left="0" right="1" top="1" bottom="0"/>
        <limitY/>
        <curve name="/estimator/state/r" color="#1f77b4"/>
        <curve name="/estimator/state/smoothed/r" color="#9467bd"/>
        <curve name="/vehicle/ground_truth/r" color="#d62728"/>
       </plot>
      </DockArea>
     </DockSplitter>
     <DockSplitter orientation="-" sizes="0.333333;0.333333;0.333333" count="3">
      <DockArea name="state sideslip">
       <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
        <range left="0" right="1" top="1" bottom="0"/>
        <limitY/>
        <curve name="/estimator/state/sideslip" color="#1f77b4"/>
        <curve name="/estimator/state/smoothed/sideslip" color="#9467bd"/>
        <curve name="/vehicle/ground_truth/sideslip" color="#d62728"/>
       </plot>
      </DockArea>
      <DockArea name="state roll">
       <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
        <range left="0" right="1" top="1" bottom="0"/>
        <limitY/>
        <curve name="/estimator/state/roll" color="#1f77b4"/>
        <curve name="/estimator/state/smoothed/roll" color="#9467bd"/>
        <curve name="/vehicle/ground_truth/roll" color="#d62728"/>
       </plot>
      </DockArea>
      <DockArea name="state p">
       <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
        <range left="0" right="1" top="1" bottom="0"/>
        <limitY/>
        <curve name="/estimator/state/p" color="#1f77b4"/>
        <curve name="/estimator/state/smoothed/p" color="#9467bd"/>
        <curve name="/vehicle/ground_truth/p" color="#d62728"/>
       </plot>
      </DockArea>
     </DockSplitter>
    </DockSplitter>
   </Container>
  </Tab>
  <Tab tab_name="innovations" containers="1">
   <Container>
    <DockSplitter orientation="-" sizes="0.333333;0.333333;0.333333" count="3">
     <DockSplitter orientation="|" sizes="0.500000;0.500000" count="2">
      <DockArea name="innovation ax_front">
       <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
        <range left="0" right="1" top="1" bottom="0"/>
        <limitY/>
        <curve name="ax_front innovation / std" color="#1f77b4"/>
       </plot>
      </DockArea>
      <DockArea name="innovation ay_front">
       <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
        <range left="0" right="1" top="1" bottom="0"/>
        <limitY/>
        <curve name="ay_front innovation / std" color="#1f77b4"/>
       </plot>
      </DockArea>
     </DockSplitter>
     <DockSplitter orientation="|" sizes="0.500000;0.500000" count="2">
      <DockArea name="innovation ax_rear">
       <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
        <range left="0" right="1" top="1" bottom="0"/>
        <limitY/>
        <curve name="ax_rear innovation / std" color="#1f77b4"/>
       </plot>
      </DockArea>
      <DockArea name="innovation ay_rear">
       <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
        <range left="0" right="1" top="1" bottom="0"/>
        <limitY/>
        <curve name="ay_rear innovation / std" color="#1f77b4"/>
       </plot>
      </DockArea>
     </DockSplitter>
     <DockSplitter orientation="|" sizes="0.500000;0.500000" count="2">
      <DockArea name="NIS">
       <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
        <range left="0" right="1" top="1" bottom="0"/>
        <limitY/>
        <curve name="/estimator/innovations/nis" color="#1f77b4"/>
        <curve name="/estimator/innovations/dof" color="#2ca02c"/>
       </plot>
      </DockArea>
      <DockArea name="diagnostics">
       <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
        <range left="0" right="1" top="1" bottom="0"/>
        <limitY/>
        <curve name="/diagnostics/vehicle_estimator/ekf_node: filter/level" color="#d62728"/>
        <curve name="/diagnostics/vehicle_estimator/ekf_node: filter/update_rate_hz" color="#1f77b4"/>
       </plot>
      </DockArea>
     </DockSplitter>
    </DockSplitter>
   </Container>
  </Tab>
  <currentTabIndex index="0"/>
 </tabbed_widget>
 <use_relative_time_offset enabled="1"/>
 <Plugins>
  <plugin ID="DataLoad ROS2 bags">
   <use_header_stamp value="true"/>
   <discard_large_arrays value="true"/>
   <max_array_size value="100"/>
   <boolean_strings_to_number value="true"/>
   <remove_suffix_from_strings value="true"/>
   <selected_topics value="/estimator/parameters;/estimator/state;/estimator/innovations;/estimator/tyre_loads;/vehicle/ground_truth;/diagnostics"/>
  </plugin>
  <plugin ID="ROS2 Topic Subscriber">
   <use_header_stamp value="true"/>
   <discard_large_arrays value="true"/>
   <max_array_size value="100"/>
   <boolean_strings_to_number value="true"/>
   <remove_suffix_from_strings value="true"/>
   <selected_topics value="/estimator/parameters;/estimator/state;/estimator/innovations;/estimator/tyre_loads;/vehicle/ground_truth;/diagnostics"/>
  </plugin>
 </Plugins>
 <previouslyLoaded_Datafiles/>
 <previouslyLoaded_Streamer name="ROS2 Topic Subscriber"/>
 <customMathEquations>
  <snippet name="h -2 sigma (clipped)">
   <global/>
   <function>return math.max(value - 2 * v1, v2)</function>
   <linked_source>/estimator/parameters/parameters[0]/value</linked_source>
   <additional_sources>
    <v1>/estimator/parameters/parameters[0]/std</v1>
    <v2>/estimator/parameters/parameters[0]/lower</v2>
   </additional_sources>
  </snippet>
  <snippet name="h +2 sigma (clipped)">
   <global/>
   <function>return math.min(value + 2 * v1, v2)</function>
   <linked_source>/estimator/parameters/parameters[0]/value</linked_source>
   <additional_sources>
    <v1>/estimator/parameters/parameters[0]/std</v1>
    <v2>/estimator/parameters/parameters[0]/upper</v2>
   </additional_sources>
  </snippet>
  <snippet name="h log10 1-sigma">
   <global/>
   <function>return math.log(value, 10)</function>
   <linked_source>/estimator/parameters/parameters[0]/std</linked_source>
   <additional_sources/>
  </snippet>
  <snippet name="b -2 sigma (clipped)">
   <global/>
   <function>return math.max(value - 2 * v1, v2)</function>
   <linked_source>/estimator/parameters/parameters[1]/value</linked_source>
   <additional_sources>
    <v1>/estimator/parameters/parameters[1]/std</v1>
    <v2>/estimator/parameters/parameters[1]/lower</v2>
   </additional_sources>
  </snippet>
  <snippet name="b +2 sigma (clipped)">
   <global/>
   <function>return math.min(value + 2 * v1, v2)</function>
   <linked_source>/estimator/parameters/parameters[1]/value</linked_source>
   <additional_sources>
    <v1>/estimator/parameters/parameters[1]/std</v1>
    <v2>/estimator/parameters/parameters[1]/upper</v2>
   </additional_sources>
  </snippet>
  <snippet name="b log10 1-sigma">
   <global/>
   <function>return math.log(value, 10)</function>
   <linked_source>/estimator/parameters/parameters[1]/std</linked_source>
   <additional_sources/>
  </snippet>
  <snippet name="ax_front innovation / std">
   <global/>
   <function>return value / v1</function>
   <linked_source>/estimator/innovations/sensors[0]/innovation</linked_source>
   <additional_sources>
    <v1>/estimator/innovations/sensors[0]/std</v1>
   </additional_sources>
  </snippet>
  <snippet name="ay_front innovation / std">
   <global/>
   <function>return value / v1</function>
   <linked_source>/estimator/innovations/sensors[1]/innovation</linked_source>
   <additional_sources>
    <v1>/estimator/innovations/sensors[1]/std</v1>
   </additional_sources>
  </snippet>
  <snippet name="ax_rear innovation / std">
   <global/>
   <function>return value / v1</function>
   <linked_source>/estimator/innovations/sensors[2]/innovation</linked_source>
   <additional_sources>
    <v1>/estimator/innovations/sensors[2]/std</v1>
   </additional_sources>
  </snippet>
  <snippet name="ay_rear innovation / std">
   <global/>
   <function>return value / v1</function>
   <linked_source>/estimator/innovations/sensors[3]/innovation</linked_source>
   <additional_sources>
    <v1>/estimator/innovations/sensors[3]/std</v1>
   </additional_sources>
  </snippet>
 </customMathEquations>
 <snippets/>
</root>
