// Validates a glTF file with the Khronos glTF-Validator; prints its report as JSON. External
// resources (buffers, images) are read from beside the file.
const validator = require('gltf-validator');
const fs = require('fs');
const nodePath = require('path');
const path = process.argv[2];
const dir = nodePath.dirname(path);
validator.validateBytes(new Uint8Array(fs.readFileSync(path)), {
  uri: path,
  externalResourceFunction: (uri) => new Promise((resolve, reject) => {
    fs.readFile(nodePath.join(dir, decodeURIComponent(uri)), (err, data) => err ? reject(err.toString()) : resolve(new Uint8Array(data)));
  }),
})
  .then((report) => console.log(JSON.stringify(report.issues)))
  .catch((error) => { console.error(String(error)); process.exit(1); });
