# A file with nothing but comments.
# schema_version: 1
