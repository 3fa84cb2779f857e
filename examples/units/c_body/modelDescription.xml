<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="SpringBodyC" description="A point on a spring and a damper under the tool, in C (an example written from docs/ports.md)" instantiationToken="{5b1e0c3a-7d2f-4a61-9e88-2c0e6f1d3a47}" generationTool="written by hand" variableNamingConvention="structured">
	<CoSimulation modelIdentifier="SpringBodyC" canGetAndSetFMUState="true" canSerializeFMUState="false" canHandleVariableCommunicationStepSize="true"/>
	<LogCategories>
		<Category name="logStatusError" description="Log messages with fmi3Error status."/>
	</LogCategories>
	<ModelVariables>
		<Float64 name="time" valueReference="0" causality="independent" variability="continuous"/>
		<Float64 name="m" valueReference="1" description="the point's mass, kg" causality="parameter" variability="tunable" start="0.01"/>
		<Float64 name="k" valueReference="2" description="its spring, N/m" causality="parameter" variability="tunable" start="20"/>
		<Float64 name="c" valueReference="3" description="its damper, N s/m" causality="parameter" variability="tunable" start="0.5"/>
		<Float64 name="surface" valueReference="4" description="height of the body's top, m" causality="parameter" variability="tunable" start="0.04"/>
		<Float64 name="tool.Z" valueReference="6" description="impedance at the contact point, N s/m" causality="output" variability="continuous">
			<Dimension start="3"/>
			<Dimension start="3"/>
		</Float64>
		<Float64 name="tool.f_eq0" valueReference="7" description="equivalent force at t0, N" causality="output" variability="continuous">
			<Dimension start="3"/>
		</Float64>
		<Float64 name="tool.f_eq1" valueReference="8" description="equivalent force at t0 + H, N" causality="output" variability="continuous">
			<Dimension start="3"/>
		</Float64>
		<Float64 name="tool.t0" valueReference="9" description="start of the interval, s" causality="output"/>
		<Float64 name="tool.H" valueReference="10" description="its length, s" causality="output"/>
		<Int64 name="tool.version" valueReference="11" causality="output" variability="discrete"/>
		<Float64 name="tool.x" valueReference="12" description="contact point on the body, m" causality="output" variability="continuous">
			<Dimension start="3"/>
		</Float64>
		<Float64 name="tool.normal" valueReference="13" description="outward normal there" causality="output" variability="continuous">
			<Dimension start="3"/>
		</Float64>
		<Float64 name="tool.v" valueReference="14" description="the body's velocity there at t0, m/s" causality="output" variability="continuous">
			<Dimension start="3"/>
		</Float64>
		<Float64 name="tool.u" valueReference="15" description="the body's displacement there at t0, m" causality="output" variability="continuous">
			<Dimension start="3"/>
		</Float64>
		<Float64 name="tool.f" valueReference="16" description="force of the tool on the body at the interval's end, N" causality="input" variability="continuous" start="0 0 0">
			<Dimension start="3"/>
		</Float64>
		<Float64 name="tool.position" valueReference="17" description="the tool tip, m" causality="input" variability="continuous" start="0.05 0.04 0.05">
			<Dimension start="3"/>
		</Float64>
	</ModelVariables>
	<ModelStructure>
		<Output valueReference="6"/>
		<Output valueReference="7"/>
		<Output valueReference="8"/>
		<Output valueReference="9"/>
		<Output valueReference="10"/>
		<Output valueReference="11"/>
		<Output valueReference="12"/>
		<Output valueReference="13"/>
		<Output valueReference="14"/>
		<Output valueReference="15"/>
		<InitialUnknown valueReference="6"/>
		<InitialUnknown valueReference="7"/>
		<InitialUnknown valueReference="8"/>
		<InitialUnknown valueReference="9"/>
		<InitialUnknown valueReference="10"/>
		<InitialUnknown valueReference="11"/>
		<InitialUnknown valueReference="12"/>
		<InitialUnknown valueReference="13"/>
		<InitialUnknown valueReference="14"/>
		<InitialUnknown valueReference="15"/>
	</ModelStructure>
</fmiModelDescription>
