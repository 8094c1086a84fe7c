# openapi-python-client's configuration for the avrecon client (tests/api/clients.rs uses it).
# The generator reads JSON, text and application/octet-stream bodies only; the binary media types
# the service answers with (model.glb, artifacts, example files) are read as bytes like
# octet-stream, and the YAML of GET /openapi.yaml as text.
package_name_override: avrecon_client
project_name_override: avrecon-client
content_type_overrides:
  model/gltf-binary: application/octet-stream
  image/png: application/octet-stream
  application/x-ply: application/octet-stream
  audio/wav: application/octet-stream
  application/yaml: text/plain
