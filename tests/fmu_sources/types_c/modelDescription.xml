<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="Types" instantiationToken="{5f0e3c2a-9b1d-4e57-8a61-0c4b7d2e9f13}"
                     generationTool="hand-written C (tests/fmu_sources/types_c)" variableNamingConvention="structured">
  <CoSimulation modelIdentifier="Types" canHandleVariableCommunicationStepSize="true"/>
  <TypeDefinitions>
    <EnumerationType name="Mode">
      <Item name="off" value="1"/>
      <Item name="slow" value="2"/>
      <Item name="fast" value="3"/>
    </EnumerationType>
  </TypeDefinitions>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous"/>
    <Float64 name="gain" valueReference="1" causality="parameter" variability="fixed" start="2"/>
    <Float64 name="x" valueReference="2" causality="input" variability="continuous" start="1 2 3"><Dimension start="3"/></Float64>
    <Float64 name="y" valueReference="3" causality="output" variability="continuous" description="gain x + t, m"><Dimension start="3"/></Float64>
    <Float32 name="f32_in" valueReference="4" causality="input" variability="continuous" start="0.5 0.25"><Dimension start="2"/></Float32>
    <Float32 name="f32_out" valueReference="5" causality="output" variability="continuous"><Dimension start="2"/></Float32>
    <Int8 name="i8_in" valueReference="6" causality="input" variability="discrete" start="-3"/>
    <Int8 name="i8_out" valueReference="7" causality="output" variability="discrete"/>
    <UInt8 name="u8_in" valueReference="8" causality="input" variability="discrete" start="200"/>
    <UInt8 name="u8_out" valueReference="9" causality="output" variability="discrete"/>
    <Int16 name="i16_in" valueReference="10" causality="input" variability="discrete" start="-300"/>
    <Int16 name="i16_out" valueReference="11" causality="output" variability="discrete"/>
    <UInt16 name="u16_in" valueReference="12" causality="input" variability="discrete" start="60000"/>
    <UInt16 name="u16_out" valueReference="13" causality="output" variability="discrete"/>
    <Int32 name="i32_in" valueReference="14" causality="input" variability="discrete" start="-2000000000"/>
    <Int32 name="i32_out" valueReference="15" causality="output" variability="discrete"/>
    <UInt32 name="u32_in" valueReference="16" causality="input" variability="discrete" start="4000000000"/>
    <UInt32 name="u32_out" valueReference="17" causality="output" variability="discrete"/>
    <Int64 name="i64_in" valueReference="18" causality="input" variability="discrete" start="5000000000"/>
    <Int64 name="i64_out" valueReference="19" causality="output" variability="discrete"/>
    <UInt64 name="u64_in" valueReference="20" causality="input" variability="discrete" start="18000000000000000000"/>
    <UInt64 name="u64_out" valueReference="21" causality="output" variability="discrete"/>
    <Boolean name="flag_in" valueReference="22" causality="input" variability="discrete" start="false"/>
    <Boolean name="flag_out" valueReference="23" causality="output" variability="discrete"/>
    <String name="label" valueReference="24" causality="parameter" variability="fixed"><Start value="abc"/></String>
    <String name="text" valueReference="25" causality="output" variability="discrete"/>
    <Binary name="blob_in" valueReference="26" causality="input" variability="discrete"><Start value="0a0b"/></Binary>
    <Binary name="blob_out" valueReference="27" causality="output" variability="discrete"/>
    <Enumeration name="mode" valueReference="28" declaredType="Mode" causality="parameter" variability="fixed" start="2"/>
    <Enumeration name="mode_out" valueReference="29" declaredType="Mode" causality="output" variability="discrete"/>
    <Float64 name="m" valueReference="30" causality="output" variability="continuous"><Dimension start="2"/><Dimension start="3"/></Float64>
    <UInt64 name="n" valueReference="31" causality="structuralParameter" variability="fixed" start="4"/>
    <Float64 name="ramp" valueReference="32" causality="output" variability="continuous"><Dimension valueReference="31"/></Float64>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="3"/> <Output valueReference="5"/> <Output valueReference="7"/> <Output valueReference="9"/>
    <Output valueReference="11"/> <Output valueReference="13"/> <Output valueReference="15"/> <Output valueReference="17"/>
    <Output valueReference="19"/> <Output valueReference="21"/> <Output valueReference="23"/> <Output valueReference="25"/>
    <Output valueReference="27"/> <Output valueReference="29"/> <Output valueReference="30"/> <Output valueReference="32"/>
  </ModelStructure>
</fmiModelDescription>
