// Validates a glTF file with the Khronos glTF-Validator; prints its report as JSON.
const validator = require('gltf-validator');
const fs = require('fs');
const path = process.argv[2];
validator.validateBytes(new Uint8Array(fs.readFileSync(path)), { uri: path })
  .then((report) => console.log(JSON.stringify(report.issues)))
  .catch((error) => { console.error(String(error)); process.exit(1); });
