// The manifest contract in one place: python/attt2m/manifest.schema.json (docs/contract.md
// "manifest.json"). Here (1) web/src/manifest.ts's `Manifest` type, read with the TypeScript compiler,
// has the schema's fields, optional-ness and types; (2) the shipped and fixture manifests are valid
// under the schema (a validator of the schema's keywords, below: it refuses any keyword it does not
// implement, so the schema cannot grow one that goes unchecked here); (3) the app refuses another version.
import { existsSync, readFileSync } from "node:fs";
import { fileURLToPath, pathToFileURL } from "node:url";
import ts from "typescript";
import { describe, expect, it } from "vitest";
import { GRAPH_KEYS, MANIFEST_VERSION, ManifestError, parseManifest } from "../src/manifest";

type Json = null | boolean | number | string | Json[] | { [k: string]: Json };
type Schema = { [k: string]: Json };

const schema = JSON.parse(readFileSync(new URL("../../python/attt2m/manifest.schema.json", import.meta.url), "utf8")) as Schema;
const shipped = process.env.ATTT2M_PUBLIC_DIR ? pathToFileURL(`${process.env.ATTT2M_PUBLIC_DIR}/models/manifest.json`) : new URL("../../public/models/manifest.json", import.meta.url);
const fixture = new URL("fixtures/guided/manifest.json", import.meta.url);
const residualFixture = new URL("fixtures/residual/manifest.json", import.meta.url); // a model with a residual generator
const read = (u: URL) => JSON.parse(readFileSync(u, "utf8")) as { [k: string]: Json };

// ---- shapes: what a TypeScript type and a schema are compared by -------------------------------
type Shape =
  | { kind: "string" | "number" | "boolean" | "null" | "unknown" }
  | { kind: "literal"; values: Json[] } // a const, or an enum (sorted)
  | { kind: "array"; items: Shape }
  | { kind: "object"; props: Record<string, { optional: boolean; shape: Shape }>; rest: Shape | null } // rest: other keys' values (null: closed)
  | { kind: "union"; members: Shape[] };

const key = (x: unknown) => JSON.stringify(x);

function union(members: Shape[]): Shape {
  const flat = members.flatMap((m) => (m.kind === "union" ? m.members : [m]));
  const lits = flat.flatMap((m) => (m.kind === "literal" ? m.values : []));
  const rest = flat.filter((m) => m.kind !== "literal");
  const all = [...(lits.length ? [{ kind: "literal", values: [...new Set(lits.map(key))].sort().map((v) => JSON.parse(v) as Json) } as Shape] : []), ...rest];
  return all.length === 1 ? all[0] : { kind: "union", members: all.sort((a, b) => key(a).localeCompare(key(b))) };
}

function tsShapes(): Shape {
  const file = fileURLToPath(new URL("../src/manifest.ts", import.meta.url));
  const program = ts.createProgram([file], { strict: true, target: ts.ScriptTarget.ES2022, noEmit: true, skipLibCheck: true, types: [] });
  const checker = program.getTypeChecker();
  const source = program.getSourceFile(file)!;
  const decl = source.statements.find((s): s is ts.InterfaceDeclaration => ts.isInterfaceDeclaration(s) && s.name.text === "Manifest");
  if (!decl) throw new Error("web/src/manifest.ts has no interface Manifest");
  const shape = (t: ts.Type, where: string): Shape => {
    const f = t.flags;
    if (f & (ts.TypeFlags.Unknown | ts.TypeFlags.Any)) return { kind: "unknown" };
    if (f & ts.TypeFlags.Boolean) return { kind: "boolean" };
    if (f & ts.TypeFlags.String) return { kind: "string" };
    if (f & ts.TypeFlags.Number) return { kind: "number" };
    if (f & ts.TypeFlags.Null) return { kind: "null" };
    if (t.isStringLiteral() || t.isNumberLiteral()) return { kind: "literal", values: [t.value] };
    if (f & ts.TypeFlags.BooleanLiteral) return { kind: "literal", values: [checker.typeToString(t) === "true"] };
    if (t.isUnion()) return union(t.types.filter((m) => !(m.flags & ts.TypeFlags.Undefined)).map((m) => shape(m, where)));
    if (checker.isTupleType(t)) {
      const elems = checker.getTypeArguments(t as ts.TypeReference).map((e) => shape(e, where));
      if (elems.some((e) => e.kind !== "literal" || e.values.length !== 1)) throw new Error(`${where}: a tuple of other than literals`);
      return { kind: "literal", values: [elems.map((e) => (e as { values: Json[] }).values[0])] };
    }
    if (checker.isArrayType(t)) return { kind: "array", items: shape(checker.getTypeArguments(t as ts.TypeReference)[0], `${where}[]`) };
    if (f & ts.TypeFlags.Object || t.isIntersection()) {
      const props: Record<string, { optional: boolean; shape: Shape }> = {};
      for (const p of checker.getPropertiesOfType(t)) {
        props[p.name] = { optional: (p.flags & ts.SymbolFlags.Optional) !== 0, shape: shape(checker.getTypeOfSymbol(p), where ? `${where}.${p.name}` : p.name) };
      }
      const index = checker.getIndexInfoOfType(t, ts.IndexKind.String);
      return { kind: "object", props, rest: index ? shape(index.type, `${where}.*`) : null };
    }
    throw new Error(`${where}: type ${checker.typeToString(t)} is not one this test reads`);
  };
  return shape(checker.getTypeAtLocation(decl), "");
}

function resolve(s: Schema): Schema {
  const ref = s.$ref;
  if (typeof ref !== "string") return s;
  if (!ref.startsWith("#/$defs/")) throw new Error(`$ref ${ref}: only #/$defs/NAME`);
  return resolve((schema.$defs as Record<string, Schema>)[ref.slice(8)]);
}

function schemaShape(s0: Schema): Shape {
  const s = resolve(s0);
  if ("const" in s) return { kind: "literal", values: [s.const] };
  if (Array.isArray(s.enum)) return union(s.enum.map((v) => ({ kind: "literal", values: [v] })));
  if (Array.isArray(s.type)) return union(s.type.map((t) => schemaShape({ ...s, type: t })));
  switch (s.type) {
    case "string":
    case "boolean":
    case "null":
      return { kind: s.type };
    case "number":
    case "integer":
      return { kind: "number" };
    case "array":
      return { kind: "array", items: s.items ? schemaShape(s.items as Schema) : { kind: "unknown" } };
    case "object": {
      const required = (s.required ?? []) as string[];
      const props = Object.fromEntries(Object.entries((s.properties ?? {}) as Record<string, Schema>).map(([k, v]) => [k, { optional: !required.includes(k), shape: schemaShape(v) }]));
      const extra = s.additionalProperties;
      return { kind: "object", props, rest: extra === false ? null : extra && typeof extra === "object" ? schemaShape(extra as Schema) : { kind: "unknown" } };
    }
    default:
      return { kind: "unknown" };
  }
}

/** Where the type (a) and the schema (b) differ, one line each. */
function differences(a: Shape, b: Shape, at = "(manifest)"): string[] {
  if (a.kind === "object" && b.kind === "object") {
    const out: string[] = [];
    for (const k of new Set([...Object.keys(a.props), ...Object.keys(b.props)])) {
      const p = at === "(manifest)" ? k : `${at}.${k}`;
      const ta = a.props[k];
      const sb = b.props[k];
      if (!ta) out.push(`${p}: in the schema, not in the Manifest type`);
      else if (!sb) out.push(`${p}: in the Manifest type, not in the schema`);
      else {
        if (ta.optional !== sb.optional) out.push(`${p}: ${ta.optional ? "optional" : "required"} in the type, ${sb.optional ? "optional" : "required"} in the schema`);
        out.push(...differences(ta.shape, sb.shape, p));
      }
    }
    if ((a.rest === null) !== (b.rest === null)) out.push(`${at}: ${a.rest ? "open" : "closed"} in the type (index signature), ${b.rest ? "open" : "closed"} in the schema (additionalProperties)`);
    else if (a.rest && b.rest) out.push(...differences(a.rest, b.rest, `${at}.*`));
    return out;
  }
  if (a.kind === "array" && b.kind === "array") return differences(a.items, b.items, `${at}[]`);
  if (a.kind === "union" && b.kind === "union" && a.members.length === b.members.length) return a.members.flatMap((m, i) => differences(m, b.members[i], at));
  return key(a) === key(b) ? [] : [`${at}: the type is ${key(a)}, the schema ${key(b)}`];
}

// ---- a validator of the schema's keywords -----------------------------------------------------
const ANNOTATIONS = new Set(["$schema", "$id", "title", "description"]);
const KEYWORDS = new Set(["$ref", "$defs", "type", "const", "enum", "properties", "required", "additionalProperties", "items", "minItems", "maxItems", "uniqueItems", "minLength", "pattern", "minimum", "maximum", "exclusiveMinimum", "minProperties", "if", "then", "else"]);

const typeOk = (t: string, x: Json) =>
  t === "null" ? x === null : t === "array" ? Array.isArray(x) : t === "object" ? x !== null && typeof x === "object" && !Array.isArray(x) : t === "integer" ? Number.isInteger(x) : t === "number" ? typeof x === "number" && Number.isFinite(x) : typeof x === t;

function validate(x: Json, s0: Schema, at = "(manifest)"): string[] {
  const s = resolve(s0);
  for (const k of Object.keys(s)) if (!KEYWORDS.has(k) && !ANNOTATIONS.has(k)) throw new Error(`schema keyword ${k} at ${at}: not implemented by this test's validator`);
  const sub = (k: string | number) => (at === "(manifest)" ? String(k) : `${at}.${k}`);
  const types = s.type === undefined ? null : ([] as Json[]).concat(s.type).map(String);
  if (types && !types.some((t) => typeOk(t, x))) return [`${at}: not of type ${types.join(" or ")}`];
  const out: string[] = [];
  if ("const" in s && key(x) !== key(s.const)) out.push(`${at}: must be ${key(s.const)}`);
  if (Array.isArray(s.enum) && !s.enum.some((v) => key(v) === key(x))) out.push(`${at}: must be one of ${key(s.enum)}`);
  if (typeof x === "number") {
    if (typeof s.minimum === "number" && x < s.minimum) out.push(`${at}: < ${s.minimum}`);
    if (typeof s.maximum === "number" && x > s.maximum) out.push(`${at}: > ${s.maximum}`);
    if (typeof s.exclusiveMinimum === "number" && x <= s.exclusiveMinimum) out.push(`${at}: <= ${s.exclusiveMinimum}`);
  }
  if (typeof x === "string") {
    if (typeof s.minLength === "number" && x.length < s.minLength) out.push(`${at}: shorter than ${s.minLength}`);
    if (typeof s.pattern === "string" && !new RegExp(s.pattern, "u").test(x)) out.push(`${at}: does not match ${s.pattern}`);
  }
  if (Array.isArray(x)) {
    if (typeof s.minItems === "number" && x.length < s.minItems) out.push(`${at}: fewer than ${s.minItems} items`);
    if (typeof s.maxItems === "number" && x.length > s.maxItems) out.push(`${at}: more than ${s.maxItems} items`);
    if (s.uniqueItems === true && new Set(x.map(key)).size !== x.length) out.push(`${at}: items not unique`);
    if (s.items) x.forEach((v, i) => out.push(...validate(v, s.items as Schema, sub(i))));
  }
  if (x !== null && typeof x === "object" && !Array.isArray(x)) {
    const props = (s.properties ?? {}) as Record<string, Schema>;
    for (const r of (s.required ?? []) as string[]) if (!(r in x)) out.push(`${sub(r)}: missing`);
    if (typeof s.minProperties === "number" && Object.keys(x).length < s.minProperties) out.push(`${at}: fewer than ${s.minProperties} fields`);
    for (const [k, v] of Object.entries(x)) {
      if (k in props) out.push(...validate(v, props[k], sub(k)));
      else if (s.additionalProperties === false) out.push(`${sub(k)}: not in the schema`);
      else if (s.additionalProperties && typeof s.additionalProperties === "object") out.push(...validate(v, s.additionalProperties as Schema, sub(k)));
    }
  }
  if (s.if && typeof s.if === "object") {
    const branch = validate(x, s.if as Schema, at).length === 0 ? s.then : s.else;
    if (branch && typeof branch === "object") out.push(...validate(x, branch as Schema, at));
  }
  return out;
}

// ---- the tests ----------------------------------------------------------------------------------
describe("manifest.schema.json and web/src/manifest.ts", () => {
  it("the Manifest type has the schema's fields, optional-ness and types", () => {
    const type = tsShapes();
    expect(differences(type, schemaShape(schema))).toEqual([]);
    // the comparison sees what it should: a field the type lacks, or one of another type, is a difference
    const edited = structuredClone(schema) as any;
    edited.properties.generator.properties.new_field = { type: "string" };
    edited.properties.generator.properties.n_head = { type: "string" };
    edited.properties.files.required.push("golden");
    delete edited.properties.precision.additionalProperties;
    edited.properties.skeleton.properties.grounding.properties.foot_joints.items = { type: "string" };
    expect(differences(type, schemaShape(edited))).toEqual([
      'skeleton.grounding.foot_joints[]: the type is {"kind":"number"}, the schema {"kind":"string"}',
      'generator.n_head: the type is {"kind":"number"}, the schema {"kind":"string"}',
      "generator.new_field: in the schema, not in the Manifest type",
      "files.golden: optional in the type, required in the schema",
      "precision: closed in the type (index signature), open in the schema (additionalProperties)",
    ]);
  });

  it("the worker's graphs are the schema's graph files", () => {
    const files = (schema.properties as Schema).files as Schema;
    const graphs = Object.entries(files.properties as Schema).filter(([, v]) => key(v) === key({ $ref: "#/$defs/graph" }));
    expect([...GRAPH_KEYS].sort()).toEqual(graphs.map(([k]) => k).sort());
  });

  it("this app's version is the schema's", () => {
    expect(schema.$schema).toBe("https://json-schema.org/draft/2020-12/schema");
    expect((schema.properties as Record<string, Schema>).version.const).toBe(MANIFEST_VERSION);
  });

  it("the fixture manifest and the shipped one are valid under the schema, and the app reads them", () => {
    const manifests: [string, URL][] = [["web/test/fixtures/guided", fixture], ["web/test/fixtures/residual", residualFixture]];
    if (existsSync(shipped)) manifests.push(["public/models", shipped]);
    for (const [name, url] of manifests) {
      const m = read(url);
      expect(validate(m, schema), name).toEqual([]);
      expect(parseManifest(m).version, name).toBe(MANIFEST_VERSION);
    }
  });

  it("the validator refuses what the schema refuses", () => {
    const good = read(fixture);
    const errors = (edit: (m: any) => void) => {
      const m = structuredClone(good);
      edit(m);
      return validate(m, schema);
    };
    expect(errors((m) => (m.version = 4))).toEqual([`version: must be ${MANIFEST_VERSION}`]);
    expect(errors((m) => delete m.generator.end_id)).toEqual(["generator.end_id: missing"]);
    expect(errors((m) => (m.generator.n_head = "2"))).toEqual(["generator.n_head: not of type integer"]);
    expect(errors((m) => (m.generator.n_head = 2.5))).toEqual(["generator.n_head: not of type integer"]);
    expect(errors((m) => (m.sampling.extra = 1))).toEqual(["sampling.extra: not in the schema"]);
    expect(errors((m) => (m.files.word_kv.sha256 = "ABC"))).toEqual(["files.word_kv.sha256: does not match ^[0-9a-f]{64}$"]);
    expect(errors((m) => (m.files.word_kv.path = "../x.onnx"))).toHaveLength(1);
    expect(errors((m) => delete m.files.golden)).toEqual([]); // golden.json is optional
    expect(errors((m) => (m.evaluation = { any: ["thing"] }))).toEqual([]); // evaluation is results.json as it is
    expect(errors((m) => (m.decoder.reads_sentence = false))).toEqual(['decoder.inputs: must be ["codes"]']);
    expect(errors((m) => (m.skeleton.grounding.floor_quantile = 2))).toEqual(["skeleton.grounding.floor_quantile: > 1"]);
    expect(errors((m) => delete m.residual)).toEqual(["residual: missing"]);
    expect(errors((m) => delete m.decoder.code_layers)).toEqual(["decoder.code_layers: missing"]);
    const res = read(residualFixture);
    const resErrors = (edit: (m: any) => void) => {
      const m = structuredClone(res);
      edit(m);
      return validate(m, schema);
    };
    expect(resErrors(() => undefined)).toEqual([]);
    expect(resErrors((m) => (m.residual.word_attention = false))).toEqual(['residual.inputs: must be ["codes","layer","sentence","code_mask"]']);
    expect(resErrors((m) => (m.residual.sampling.seed_xor = 1))).toEqual(["residual.sampling.seed_xor: must be 2147483648"]);
    expect(resErrors((m) => (m.residual.sampling.temperature = 0))).toEqual([]); // argmax
    expect(resErrors((m) => (m.residual.layers = 0))).toEqual(["residual.layers: < 1"]);
  });

  it("the app refuses a residual generator the manifest does not describe consistently", () => {
    const res = read(residualFixture);
    const parse = (edit: (m: any) => void) => () => {
      const m = structuredClone(res);
      edit(m);
      return parseManifest(m);
    };
    expect(parse(() => undefined)().residual?.layers).toBe(2);
    expect(parse((m) => (m.decoder.code_layers = 2))).toThrow('manifest.json: "decoder.code_layers" must equal residual.layers + 1 = 3, got 2');
    expect(parse((m) => (m.residual = null))).toThrow('manifest.json: "decoder.code_layers" must be 1 without a residual generator (residual is null), got 3');
    expect(parse((m) => ((m.residual = null), (m.decoder.code_layers = 1)))).toThrow('manifest.json: "files.residual_step" is there, but residual is null');
    expect(parse((m) => delete m.files.residual_step)).toThrow('manifest.json: missing field "files.residual_step.path"');
    expect(parse((m) => (m.residual.inputs = ["codes", "layer", "sentence", "code_mask"]))).toThrow('"residual.inputs" must be ["codes","layer","sentence","words","word_mask","code_mask"]');
    expect(parse((m) => (m.residual.sampling.seed_xor = 0))).toThrow('"residual.sampling.seed_xor" must be 2147483648, got 0');
    expect(parse((m) => (m.residual.sampling.temperature = -0.5))).toThrow('"residual.sampling.temperature" must be >= 0 (0 = argmax)');
    expect(parse((m) => delete m.decoder.code_layers)).toThrow('manifest.json: missing field "decoder.code_layers"');
    const shipped = read(fixture); // no residual generator: code_layers 1, no residual_step
    expect(parseManifest(shipped).residual).toBeNull();
  });
});

describe("a manifest of another version", () => {
  const good = read(fixture);
  const parse = (version: Json) => () => parseManifest({ ...structuredClone(good), version });
  it("is refused with the version found and the one this app reads", () => {
    expect(parse(MANIFEST_VERSION - 1)).toThrow(ManifestError);
    expect(parse(1)).toThrow(`manifest.json is version 1: this app reads version ${MANIFEST_VERSION} only (it is an older export: re-run the ONNX export (attt2m export); docs/contract.md "Versions")`);
    expect(parse(MANIFEST_VERSION + 1)).toThrow(`manifest.json is version ${MANIFEST_VERSION + 1}: this app reads version ${MANIFEST_VERSION} only (it is newer than this app: update the app;`);
    expect(parse(String(MANIFEST_VERSION))).toThrow(`manifest.json is version "${MANIFEST_VERSION}": this app reads version ${MANIFEST_VERSION} only`);
    const none = structuredClone(good);
    delete none.version;
    expect(() => parseManifest(none)).toThrow('manifest.json: missing field "version"');
  });
});
