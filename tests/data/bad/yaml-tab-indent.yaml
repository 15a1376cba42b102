# Indented with a tab instead of spaces.
schema_version: 1
name: tab-indented
route:
	- type: straight
	  length_m: 5.0
