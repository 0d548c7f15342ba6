// Validates .glb files with the Khronos glTF validator (npm `gltf-validator`, installed by
// tools/setup.sh into ~/.cache/vqface/gltf-validator, or VQFACE_GLTF_VALIDATOR):
//   node tools/gltf_validate.mjs FILE.glb ...
// prints one JSON line per file: {"file", "errors", "warnings", "infos", "messages": [...]}.
import { readFileSync } from "node:fs";
import { createRequire } from "node:module";

const dir =
  process.env.VQFACE_GLTF_VALIDATOR ||
  `${process.env.HOME || "/root"}/.cache/vqface/gltf-validator`;
let validator;
try {
  validator = createRequire(`${dir}/`)("gltf-validator");
} catch (e) {
  console.error(`gltf_validate: no gltf-validator under ${dir}: run tools/setup.sh (${e.message})`);
  process.exit(2);
}
for (const file of process.argv.slice(2)) {
  const report = await validator.validateBytes(new Uint8Array(readFileSync(file)), {
    maxIssues: 100,
  });
  const i = report.issues;
  console.log(
    JSON.stringify({
      file,
      errors: i.numErrors,
      warnings: i.numWarnings,
      infos: i.numInfos,
      messages: i.messages.slice(0, 20).map((m) => `${m.code} ${m.pointer ?? ""}: ${m.message}`),
    }),
  );
}
