// Validates a .glb with the Khronos glTF validator; prints its report's counts as JSON
// and exits non-zero when it finds errors.
import { readFileSync } from "node:fs";
import validator from "gltf-validator";

const path = process.argv[2];
const bytes = new Uint8Array(readFileSync(path));
const report = await validator.validateBytes(bytes, { maxIssues: 100 });
const i = report.issues;
console.log(JSON.stringify({
  errors: i.numErrors, warnings: i.numWarnings, infos: i.numInfos,
  messages: i.messages.filter((m) => m.severity <= 1).map((m) => `${m.code}: ${m.message} (${m.pointer ?? ""})`),
  triangles: report.info?.totalTriangleCount,
}));
process.exit(i.numErrors > 0 ? 1 : 0);
