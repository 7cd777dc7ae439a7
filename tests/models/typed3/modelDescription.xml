<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="typed3"
    description="Mass-spring-damper with FMI 3.0 array, Float32 and integer variables"
    instantiationToken="{6b1c2c5e-4c8e-4d1e-9a57-typed3000001}"
    generationTool="fpt-cosim tests" variableNamingConvention="structured">
  <CoSimulation modelIdentifier="typed3" canHandleVariableCommunicationStepSize="true"/>
  <UnitDefinitions>
    <Unit name="kg"><BaseUnit kg="1"/></Unit>
    <Unit name="m"><BaseUnit m="1"/></Unit>
    <Unit name="mm"><BaseUnit m="1" factor="0.001"/></Unit>
    <Unit name="m/s"><BaseUnit m="1" s="-1"/></Unit>
    <Unit name="m/s2"><BaseUnit m="1" s="-2"/></Unit>
    <Unit name="N"><BaseUnit kg="1" m="1" s="-2"/><DisplayUnit name="kN" factor="1000"/></Unit>
    <Unit name="N/m"><BaseUnit kg="1" s="-2"/></Unit>
    <Unit name="N.s/m"><BaseUnit kg="1" s="-1"/></Unit>
    <Unit name="s"><BaseUnit s="1"/></Unit>
  </UnitDefinitions>
  <TypeDefinitions>
    <Float64Type name="Position" quantity="Length" unit="m"/>
  </TypeDefinitions>
  <DefaultExperiment startTime="0" stopTime="2" stepSize="0.001"/>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous" unit="s" description="simulation time"/>
    <UInt64 name="n" valueReference="1" causality="structuralParameter" variability="fixed" start="3" min="1" max="3" description="number of elements of pos and gains"/>
    <Float64 name="m" valueReference="2" causality="parameter" variability="fixed" start="1" min="1e-9" unit="kg" description="mass"/>
    <Float32 name="k" valueReference="3" causality="parameter" variability="fixed" start="100" unit="N/m" description="stiffness"/>
    <Float64 name="c" valueReference="4" causality="parameter" variability="fixed" start="2" unit="N.s/m" description="damping"/>
    <Float64 name="gains" valueReference="5" causality="parameter" variability="fixed" start="1 2 3" description="pos[i] = gains[i] * x">
      <Dimension valueReference="1"/>
    </Float64>
    <Int32 name="steps" valueReference="6" causality="parameter" variability="fixed" start="10" min="1" description="RK4 sub-steps per doStep"/>
    <Boolean name="frozen" valueReference="7" causality="parameter" variability="fixed" start="false" description="true: the state does not move"/>
    <String name="label" valueReference="8" causality="parameter" variability="fixed" description="a name, not used by the equations">
      <Start value="typed"/>
    </String>
    <Float64 name="pos" valueReference="10" causality="output" variability="continuous" declaredType="Position" description="positions gains[i] * x">
      <Dimension valueReference="1"/>
    </Float64>
    <Float64 name="table" valueReference="14" causality="output" variability="continuous" unit="m" description="table[i, j] = i * gains[j] * x">
      <Dimension start="2"/>
      <Dimension valueReference="1"/>
    </Float64>
    <Float32 name="vel32" valueReference="11" causality="output" variability="continuous" unit="m/s" description="velocity (single precision)"/>
    <Float64 name="acc" valueReference="12" causality="output" variability="continuous" unit="m/s2" description="acceleration at the current state and input"/>
    <Float32 name="pos32" valueReference="13" causality="output" variability="continuous" unit="m" description="position x (single precision)"/>
    <Float64 name="F" valueReference="20" causality="input" variability="continuous" start="0" unit="N" description="force"/>
    <Float32 name="F32" valueReference="21" causality="input" variability="continuous" start="0" unit="N" description="force (single precision)"/>
    <Int32 name="F_int" valueReference="22" causality="input" variability="discrete" start="0" description="force in N (whole newtons)"/>
    <Int8 name="F8" valueReference="23" causality="input" variability="discrete" start="0" description="force in N (whole newtons, -128..127)"/>
    <Float64 name="Fv" valueReference="24" causality="input" variability="continuous" start="0 0" unit="N" description="two more forces">
      <Dimension start="2"/>
    </Float64>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="10"/>
    <Output valueReference="11"/>
    <Output valueReference="12"/>
    <Output valueReference="13"/>
    <Output valueReference="14"/>
    <InitialUnknown valueReference="10"/>
    <InitialUnknown valueReference="11"/>
    <InitialUnknown valueReference="12"/>
    <InitialUnknown valueReference="13"/>
    <InitialUnknown valueReference="14"/>
  </ModelStructure>
</fmiModelDescription>
